#!/usr/bin/python3
"""Plot closed-loop traces written by `racer-train evaluate --trace FILE.csv`: simulated vs true
acceleration, speed and spacing over time (and the leader's speed). Several traces of the same data
(one per model) are drawn over the same truth.

Usage: /usr/bin/python3 scripts/plot_evaluate.py TRACE.csv [TRACE2.csv ...] [--labels A B ...]
                                                 [--out FILE.png] [--title TEXT]
Needs Debian's python3-matplotlib (and nothing from PyPI)."""
import argparse
import csv
import math
import os
import sys

COLUMNS = ("time_s", "spacing_m", "speed_mps", "accel_mps2", "true_spacing_m", "true_speed_mps", "true_accel_mps2",
           "lead_speed_mps")


def fail(msg):
    print(f"plot_evaluate: error: {msg}", file=sys.stderr)
    sys.exit(2)


def read_trace(path):
    if not os.path.isfile(path):
        fail(f"{path} not found (write one with racer-train evaluate ... --trace FILE.csv)")
    cols = {c: [] for c in COLUMNS}
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            fail(f"{path}: line 1: missing column(s) {', '.join(missing)} (not an evaluate trace?)")
        for line, row in enumerate(reader, start=2):
            try:
                for c in COLUMNS:
                    cols[c].append(float(row[c]) if row[c] != "" else math.nan)
            except (TypeError, ValueError):
                fail(f"{path}: line {line}: a value is not a number")
    if not cols["time_s"]:
        fail(f"{path}: no rows")
    return cols


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("traces", nargs="+")
    ap.add_argument("--labels", nargs="+", help="one name per trace (default: the file names)")
    ap.add_argument("--out", help="PNG to write (default: the first trace's name with .png)")
    ap.add_argument("--title", default=None)
    args = ap.parse_args()
    if args.labels and len(args.labels) != len(args.traces):
        fail(f"{len(args.traces)} traces but {len(args.labels)} labels")
    labels = args.labels or [os.path.splitext(os.path.basename(p))[0] for p in args.traces]
    traces = [read_trace(p) for p in args.traces]
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        fail("matplotlib is missing: apt-get install python3-matplotlib")
    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    truth = traces[0]
    t = truth["time_s"]
    axes[0].plot(t, truth["true_accel_mps2"], color="black", lw=1.4, label="truth")
    axes[1].plot(t, truth["true_speed_mps"], color="black", lw=1.4, label="truth")
    axes[1].plot(t, truth["lead_speed_mps"], color="gray", lw=0.8, ls="--", label="leader")
    axes[2].plot(t, truth["true_spacing_m"], color="black", lw=1.4, label="truth")
    for tr, label in zip(traces, labels):
        axes[0].plot(tr["time_s"], tr["accel_mps2"], lw=1.0, label=label)
        axes[1].plot(tr["time_s"], tr["speed_mps"], lw=1.0, label=label)
        axes[2].plot(tr["time_s"], tr["spacing_m"], lw=1.0, label=label)
    axes[2].axhline(0.0, color="red", lw=0.6, ls=":")
    for ax, name in zip(axes, ("acceleration (m/s²)", "speed (m/s)", "spacing (m)")):
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[2].set_xlabel("time (s)")
    axes[0].set_title(args.title or "closed loop on the test split: " + ", ".join(labels))
    fig.tight_layout()
    out = args.out or os.path.splitext(args.traces[0])[0] + ".png"
    tmp = out + ".tmp.png"
    fig.savefig(tmp, dpi=120)
    os.replace(tmp, out)  # atomic: never half a PNG
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
