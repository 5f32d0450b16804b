#!/usr/bin/python3
"""Plots of a racer-sumo run (platoon, ring or bottleneck): the speed of every vehicle over time and a
time-space diagram coloured by speed, from the run's trajectory.csv.

Usage: /usr/bin/python3 scripts/plot_platoon.py RUN_DIR [--out FILE.png] [--title TEXT]
RUN_DIR is the --out folder of racer-sumo (it holds trajectory.csv and metrics.json).
Needs Debian's python3-matplotlib (and nothing from PyPI)."""
import argparse
import csv
import json
import math
import os
import sys


def fail(msg):
    print(f"plot_platoon: error: {msg}", file=sys.stderr)
    sys.exit(2)


def read_trajectory(path):
    """vehicle -> dict of lists (t, x, v); the order of first appearance is the platoon order."""
    required = ("time_s", "vehicle", "position_m", "speed_mps")
    vehicles = {}
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in required if c not in (reader.fieldnames or [])]
        if missing:
            fail(f"{path}: line 1: missing column(s) {', '.join(missing)}")
        for line, row in enumerate(reader, start=2):
            try:
                t = float(row["time_s"])
                x = float(row["position_m"])
                v = float(row["speed_mps"])
            except (TypeError, ValueError):
                fail(f"{path}: line {line}: time_s/position_m/speed_mps is not a number")
            d = vehicles.setdefault(row["vehicle"], {"t": [], "x": [], "v": []})
            d["t"].append(t)
            d["x"].append(x)
            d["v"].append(v)
    if not vehicles:
        fail(f"{path}: no rows")
    return vehicles


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir")
    ap.add_argument("--out", help="PNG to write (default RUN_DIR/platoon.png)")
    ap.add_argument("--title", default=None)
    args = ap.parse_args()

    traj = os.path.join(args.run_dir, "trajectory.csv")
    if not os.path.isfile(traj):
        fail(f"{traj} not found (is {args.run_dir} a racer-sumo --out folder, run without --no-trajectory?)")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        fail("matplotlib is missing: apt-get install -y python3-matplotlib, and run with /usr/bin/python3")

    vehicles = read_trajectory(traj)
    metrics = {}
    mpath = os.path.join(args.run_dir, "metrics.json")
    if os.path.isfile(mpath):
        with open(mpath) as f:
            metrics = json.load(f)
    title = args.title or "{} ({}, model {}): collisions {}".format(
        metrics.get("scenario", "run"), metrics.get("backend", "?"), metrics.get("model", "?"),
        metrics.get("collisions", "?"))

    fig, (ax_v, ax_x) = plt.subplots(1, 2, figsize=(14, 5.5))
    cmap = plt.get_cmap("viridis")
    n = len(vehicles)
    for i, (vid, d) in enumerate(vehicles.items()):
        colour = "black" if i == 0 else cmap(i / max(1, n - 1))
        ax_v.plot(d["t"], d["v"], color=colour, lw=1.6 if i == 0 else 0.9, label=vid if n <= 12 else None)
    ax_v.set_xlabel("time (s)")
    ax_v.set_ylabel("speed (m/s)")
    ax_v.set_title("speed of each vehicle")
    if n <= 12:
        ax_v.legend(fontsize=7, ncol=2)
    ax_v.grid(alpha=0.3)

    # Time-space diagram: every trajectory as points coloured by speed (stop-and-go waves show as
    # dark bands travelling backwards).
    ts, xs, vs = [], [], []
    for d in vehicles.values():
        ts += d["t"]
        xs += d["x"]
        vs += d["v"]
    step = max(1, int(math.ceil(len(ts) / 200000)))  # keep the scatter light on big runs
    sc = ax_x.scatter(ts[::step], xs[::step], c=vs[::step], s=1, cmap="RdYlGn", vmin=0)
    fig.colorbar(sc, ax=ax_x, label="speed (m/s)")
    ax_x.set_xlabel("time (s)")
    ax_x.set_ylabel("position along the road (m)")
    ax_x.set_title("time-space diagram")
    fig.suptitle(title)
    fig.tight_layout()
    out = args.out or os.path.join(args.run_dir, "platoon.png")
    tmp = out + ".tmp.png"
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, out)  # atomic: a reader never sees half a PNG
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
