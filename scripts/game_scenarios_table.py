#!/usr/bin/python3
"""The table of scripts/game_scenarios_study.sh: one row per scenario and run, from each run's
metrics.json. Who drove (learned, own physics, free road, bounded, signal stops, held at a stop of its route,
handed over),
interventions by cause, collisions, red-light violations, teleports, how the run ended, and the
mean speed against SUMO alone on the same scenario and step.

Usage: game_scenarios_table.py OUT  (prints markdown)
"""
import json
import os
import sys


def pct(x):
    return "n/a" if x is None else f"{100.0 * x:.1f}"


def main(out):
    runs_dir = os.path.join(out, "runs")
    wall = {}
    if os.path.exists(os.path.join(out, "wall.tsv")):
        for line in open(os.path.join(out, "wall.tsv")):
            sc, label, s = line.rstrip("\n").split("\t")
            wall[(sc, label)] = float(s)
    rows = []
    for sc in sorted(os.listdir(runs_dir)):
        labels = sorted(d for d in os.listdir(os.path.join(runs_dir, sc)) if os.path.isdir(os.path.join(runs_dir, sc, d)))
        runs = {}
        for label in labels:
            f = os.path.join(runs_dir, sc, label, "metrics.json")
            if os.path.exists(f):
                runs[label] = json.load(open(f))
        alone = runs.get("alone")
        v_alone = alone["traffic"]["mean_speed_mps"] if alone else None
        for label in ["alone"] + [l for l in labels if l != "alone"]:
            if label not in runs:
                rows.append(f"| {sc} | {label} | (no result) |" + " |" * 13)
                continue
            m = runs[label]
            d = m.get("drivers", {})
            causes = d.get("interventions_by_cause", {})
            top = sorted(((k, v) for k, v in causes.items() if not k.endswith("_share") and v), key=lambda kv: -kv[1])
            cause_text = ", ".join(f"{k} {100.0 * v / max(1, d.get('safe_speed_bounded', 0)):.0f}" for k, v in top[:3]) or "-"
            v = m["traffic"]["mean_speed_mps"]
            dv = "" if v_alone is None or v is None or label == "alone" else f" ({100.0 * (v - v_alone) / v_alone:+.1f} %)"
            ctrl = m.get("controlled_vehicles", 0)
            who = "-" if label == "alone" or not m.get("responsible_vehicle_steps") else (
                f"{pct(d.get('learned_share'))} / {pct(d.get('own_physics_share'))} / {pct(d.get('free_road_share'))} / "
                f"{pct(d.get('safe_speed_bounded_share'))} / {pct(d.get('signal_stop_share'))} / "
                f"{pct(d.get('scheduled_stop_share'))} / {pct(d.get('handed_to_sumo_share'))}")
            rows.append(
                f"| {sc} | {label} | {m['departed']} | {ctrl} | {m['collisions']} ({m['collisions_involving_controlled']}) | "
                f"{m.get('red_light_violations', 'n/a')} | {m.get('teleports', 'n/a')} ({m.get('teleports_controlled', 'n/a')}) | "
                f"{m.get('ended_by', 'n/a')} {m['begin_s'] + m['duration_s']:.0f} s | {who} | {m.get('handovers', 0)} | {cause_text} | "
                f"{m.get('signal_stops', 0)} | {'n/a' if v is None else f'{v:.2f}'}{dv} | "
                f"{wall.get((sc, label), float('nan')):.0f} |")
    print("| scenario | run | departed | racer's cars | collisions (racer's) | red lights run | teleports (racer's) | "
          "ended by, at | drove: learned / own physics / free road / bounded / signal stop / at a stop / handed over, % | hand-overs | "
          "bounded by cause, % (top 3) | signal-stop steps | mean speed m/s (vs alone) | wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(r)
    check = os.path.join(out, "game_check.txt")
    if os.path.exists(check):
        print()
        print(open(check).read().strip())


if __name__ == "__main__":
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    main(sys.argv[1])
