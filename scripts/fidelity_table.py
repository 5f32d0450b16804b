#!/usr/bin/python3
"""The platoon-fidelity table from scripts/platoon_fidelity.sh's output folder (OUT/replay/<run>/<model>/metrics.json):
per run and model, each follower's spacing and speed RMSE against the measured follower (mean +- sd over seeds), the
per-link amplification (speed std over the leader's) simulated against measured, and how far the simulated
string instability is from the measured one: the mean over links of |ln(simulated / measured)| and the
platoon's total amplification (the product over the links). Markdown on stdout.

usage: scripts/fidelity_table.py OUT
"""
import json
import math
import os
import statistics
import sys

# platoon_fidelity.sh's models, then a catalogue's (fleet_fidelity.sh): its ACC law, racer-s and the
# recommended model of every car.
MODELS = [("ovrv_trajectory", "OVRV (trajectory)"), ("acc_trajectory", "ACC law"), ("racer", "RACER"),
          ("racer-m", "racer-m"), ("racer-mi", "racer-mi"), ("racer-s", "racer-s"), ("racer-phys", "racer-phys"),
          ("recommended", "recommended (catalogue)")]


def mean_sd(xs, digits=2):
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    if not xs:
        return "n/a"
    if len(xs) == 1:
        return f"{xs[0]:.{digits}f}"
    return f"{statistics.mean(xs):.{digits}f} ± {statistics.stdev(xs):.{digits}f}"


def load(run_dir, name):
    """metrics.json of every seed of a model (OVRV has one)."""
    out = []
    for entry in sorted(os.listdir(run_dir)):
        path = os.path.join(run_dir, entry, "metrics.json")
        if not os.path.isfile(path):
            continue
        if entry == name or (entry.startswith(name + "_s") and entry[len(name) + 2:].isdigit()):
            with open(path) as f:
                out.append(json.load(f))
    return out


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    root = os.path.join(sys.argv[1], "replay")
    print("# Fidelity to real platoons\n")
    print("Each follower driven by its own car's model (platoon_fidelity.sh: trained on its link's training split, "
          "the run's test part replayed; fleet_fidelity.sh: a catalogue's, the whole of a run every car held out); "
          "the real leader, followers start from their measured states, 1 s warm-up. Per follower: spacing RMSE (m) / "
          "speed RMSE (m/s) against the measured follower, and the link's amplification (the follower's speed std over "
          "its leader's) simulated vs measured. Mean ± sd over the seeds (OVRV: one fit). Crashes: runs with collisions.\n")
    for run in sorted(os.listdir(root)):
        run_dir = os.path.join(root, run)
        if not os.path.isdir(run_dir):
            continue
        base = load(run_dir, MODELS[0][0]) or next((load(run_dir, m) for m, _ in MODELS if load(run_dir, m)), [])
        if not base:
            continue
        followers = [f["vehicle"] for f in base[0]["replay"]]
        measured = [f["amplification_measured"] for f in base[0]["replay"]]
        print(f"## {run}\n")
        print("| model | " + " | ".join(f"{v} spacing / speed" for v in followers) + " | crashes |")
        print("|---|" + "---|" * (len(followers) + 1))
        for name, label in MODELS:
            runs = load(run_dir, name)
            if not runs:
                continue
            cells = []
            for i in range(len(followers)):
                gap = [r["replay"][i]["gap_rmse_m"] for r in runs]
                spd = [r["replay"][i]["speed_rmse_mps"] for r in runs]
                cells.append(f"{mean_sd(gap)} / {mean_sd(spd)}")
            crashes = sum(1 for r in runs if r["collisions"] > 0)
            print(f"| {label} | " + " | ".join(cells) + f" | {crashes} of {len(runs)} |")
        print()
        print("| amplification | " + " | ".join(followers) + " | platoon (product) | mean abs log error |")
        print("|---|" + "---|" * (len(followers) + 2))
        total = math.prod(m for m in measured if m is not None)
        print("| **measured** | " + " | ".join(f"{m:.2f}" for m in measured) + f" | {total:.2f} | — |")
        for name, label in MODELS:
            runs = load(run_dir, name)
            if not runs:
                continue
            cells = [mean_sd([r["replay"][i]["amplification_simulated"] for r in runs]) for i in range(len(followers))]
            totals, errors = [], []
            for r in runs:
                sim = [f["amplification_simulated"] for f in r["replay"]]
                if any(s is None for s in sim):
                    continue
                totals.append(math.prod(sim))
                errors.append(statistics.mean(abs(math.log(s / m)) for s, m in zip(sim, measured)))
            print(f"| {label} | " + " | ".join(cells) + f" | {mean_sd(totals)} | {mean_sd(errors)} |")
        print()


if __name__ == "__main__":
    main()
