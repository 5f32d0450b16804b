#!/usr/bin/python3
"""The table of scripts/learned_car_study.sh: per group, the ACC law and each learned kind on the
held-out runs (closed-loop spacing RMSE, crashes), certify's verdict, and the 10-car platoon behind
the real lead with --safety off (collisions, min gap, the fastest follower against the lead's top
speed, who drove).

Usage: learned_car_table.py OUT ACC_STUDY KIND...   (writes OUT/learned_cars.md and .json)
"""
import csv
import json
import os
import sys


def load(path):
    with open(path) as f:
        return json.load(f)


def platoon_summary(folder):
    """Collisions, min gap, who drove and the top speeds of a platoon folder (metrics.json and
    trajectory.csv, whose leader rows are the replayed lead)."""
    m = load(os.path.join(folder, "metrics.json"))
    lead_max, follower_max, fastest = 0.0, 0.0, ""
    with open(os.path.join(folder, "trajectory.csv")) as f:
        for row in csv.DictReader(f):
            v = float(row["speed_mps"])
            if row["role"] == "leader":
                lead_max = max(lead_max, v)
            elif v > follower_max:
                follower_max, fastest = v, row["vehicle"]
    drivers = m.get("drivers", {})
    return {
        "collisions": m["collisions"],
        "min_gap_m": m["min_gap_m"],
        "min_ttc_s": m["min_ttc_s"],
        "lead_max_mps": lead_max,
        "follower_max_mps": follower_max,
        "fastest": fastest,
        "over_lead": follower_max / lead_max - 1 if lead_max > 0 else None,
        "learned_share": drivers.get("learned_share"),
        "own_physics_share": drivers.get("own_physics_share"),
    }


def model_summary(g, name):
    e = load(os.path.join(g, f"eval_{name}.json"))
    files = e.get("per_file") or [e["result"]]
    out = {
        "cl_spacing_rmse_m": e["result"]["cl_spacing_rmse"],
        "crashes": sum(1 for r in files if r.get("crash")),
        "platoon": platoon_summary(os.path.join(g, f"platoon_{name}")),
    }
    cert = os.path.join(g, f"certify_{name}.json")
    if os.path.exists(cert):
        out["certified"] = load(cert)["all_proved"]
    return out


def fmt(x, nd=2):
    return "–" if x is None else f"{x:.{nd}f}"


def main():
    out_dir, acc_dir, kinds = sys.argv[1], sys.argv[2], sys.argv[3:]
    names = ["acc"] + kinds
    groups = []
    with open(os.path.join(acc_dir, "groups.tsv")) as f:
        for line in f:
            gid = line.split("\t")[0]
            g = os.path.join(out_dir, "groups", gid)
            groups.append({"group": gid, "models": {n: model_summary(g, n) for n in names}})
    with open(os.path.join(out_dir, "learned_cars.json"), "w") as f:
        json.dump({"kinds": names, "groups": groups}, f, indent=1)

    md = ["# The learned car per car (scripts/learned_car_study.sh)", ""]
    md.append("Held-out closed-loop spacing RMSE (m, crashes in brackets) and the 10-car platoon behind the real lead "
              "of the group's first held-out run, `--safety off`: collisions / the fastest follower over the lead's "
              "top speed. acc: the car's ACC law alone (trajectory fit); every learned kind is blended with it.")
    md.append("")
    head = "| group | " + " | ".join(f"{n} CL spacing" for n in names) + " | " + \
        " | ".join(f"{n} platoon" for n in names) + " | lead top speed | " + \
        " | ".join(f"{k} certified / learned" for k in kinds) + " |"
    md.append(head)
    md.append("|" + "---|" * (1 + 2 * len(names) + 1 + len(kinds)))
    for gr in groups:
        ms = gr["models"]
        cells = [gr["group"]]
        for n in names:
            c = ms[n]
            cells.append(fmt(c["cl_spacing_rmse_m"]) + (f" ({c['crashes']})" if c["crashes"] else ""))
        for n in names:
            p = ms[n]["platoon"]
            cells.append(f"{p['collisions']} / {'+' if p['over_lead'] >= 0 else ''}{100 * p['over_lead']:.0f} %")
        cells.append(fmt(ms["acc"]["platoon"]["lead_max_mps"], 1) + " m/s")
        for k in kinds:
            c = ms[k]
            share = c["platoon"]["learned_share"]
            cells.append(("yes" if c.get("certified") else "**no**") + f" / {fmt(100 * share, 0) if share is not None else '–'} %")
        md.append("| " + " | ".join(cells) + " |")
    md.append("")
    # The summary a reader wants first: per kind, over all groups.
    md.append("| model | groups | mean held-out CL spacing (m) | groups better than the ACC law | held-out crashes | "
              "platoons with a collision | platoons within lead + 10 % | worst follower over lead |")
    md.append("|---|---|---|---|---|---|---|---|")
    for n in names:
        rows = [gr["models"][n] for gr in groups]
        acc = [gr["models"]["acc"] for gr in groups]
        better = sum(1 for r, a in zip(rows, acc) if r["cl_spacing_rmse_m"] < a["cl_spacing_rmse_m"])
        md.append("| " + " | ".join([
            n, str(len(rows)),
            fmt(sum(r["cl_spacing_rmse_m"] for r in rows) / len(rows)),
            "–" if n == "acc" else f"{better} of {len(rows)}",
            str(sum(r["crashes"] for r in rows)),
            str(sum(1 for r in rows if r["platoon"]["collisions"] > 0)),
            str(sum(1 for r in rows if r["platoon"]["over_lead"] <= 0.10)),
            f"+{100 * max(r['platoon']['over_lead'] for r in rows):.0f} %",
        ]) + " |")
    md.append("")
    with open(os.path.join(out_dir, "learned_cars.md"), "w") as f:
        f.write("\n".join(md))
    print("\n".join(md))


if __name__ == "__main__":
    main()
