#!/usr/bin/python3
"""Paper-style figures of a `racer-train compare` folder, as PNG files:
  closed_loop_seed<k>.png  acceleration, speed and spacing over the test split, every model vs truth
  rdc_<d>_seed<k>.png      da/ds vs da/dv and da/dr vs da/dv per test point, violating points red,
                           one panel row per learned model, for the derivative d w.r.t. X_phy (phy),
                           the current state (total) and the whole window (window)
  loss_seed<k>.png         training and validation loss curves: MSE and the three RDC penalties
  spacing_all_seeds.png    closed-loop spacing over the test split, one panel per model, one line per
                           seed (robustness: a drifting or crashing seed shows as its own line)

Usage: /usr/bin/python3 scripts/plot_compare.py DIR [--seed 0] [--out-dir DIR/plots]
                                                    [--derivative phy|total|window|all]
DIR is the --out folder of `racer-train compare` (it holds compare.json, traces/, rdc/, models/).
Needs Debian's python3-matplotlib (and nothing from PyPI)."""
import argparse
import csv
import json
import math
import os
import sys


def fail(msg):
    print(f"plot_compare: error: {msg}", file=sys.stderr)
    sys.exit(2)


def number(text):
    """CSV field -> float; empty fields (undefined values) are NaN."""
    return float(text) if text != "" else math.nan


def read_csv(path, required):
    if not os.path.isfile(path):
        fail(f"{path} not found (was the compare run finished?)")
    cols = {c: [] for c in required}
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in required if c not in (reader.fieldnames or [])]
        if missing:
            fail(f"{path}: line 1: missing column(s) {', '.join(missing)}")
        for line, row in enumerate(reader, start=2):
            try:
                for c in required:
                    cols[c].append(number(row[c]))
            except (TypeError, ValueError):
                fail(f"{path}: line {line}: a value of {', '.join(required)} is not a number")
    if not cols[required[0]]:
        fail(f"{path}: no rows")
    return cols


def load_compare(folder):
    path = os.path.join(folder, "compare.json")
    if not os.path.isdir(folder):
        fail(f"{folder} is not a folder")
    if not os.path.isfile(path):
        fail(f"{path} not found (is {folder} the --out folder of a finished 'racer-train compare'?)")
    try:
        with open(path) as f:
            doc = json.load(f)
    except (OSError, ValueError) as e:
        fail(f"{path}: not readable JSON ({e})")
    if not isinstance(doc, dict) or doc.get("command") != "compare" or not isinstance(doc.get("runs"), list):
        fail(f"{path}: not a compare result (no command 'compare' with a list of runs)")
    return doc


def selected_runs(doc, seed):
    """OVRV runs (no seed) and the learned runs of `seed`."""
    runs = [r for r in doc["runs"] if r.get("seed") is None or r.get("seed") == seed]
    if not any(r.get("seed") == seed for r in doc["runs"]) and any(r.get("seed") is not None for r in doc["runs"]):
        seeds = sorted({r["seed"] for r in doc["runs"] if r.get("seed") is not None})
        fail(f"no learned run with seed {seed} (seeds in this comparison: {', '.join(map(str, seeds))})")
    return runs


def plot_closed_loop(plt, folder, runs, out):
    cols = ("time_s", "spacing_m", "speed_mps", "accel_mps2", "true_spacing_m", "true_speed_mps", "true_accel_mps2")
    fig, axes = plt.subplots(3, 1, figsize=(11, 9), sharex=True)
    truth = None
    for r in runs:
        tr = read_csv(os.path.join(folder, r["trace_file"]), cols)
        if truth is None:
            truth = tr
            for ax, key in zip(axes, ("true_accel_mps2", "true_speed_mps", "true_spacing_m")):
                ax.plot(tr["time_s"], tr[key], color="black", lw=1.6, label="truth")
        crash = r["test"].get("crash")
        label = r["id"] + (" (crash)" if crash else "")
        for ax, key in zip(axes, ("accel_mps2", "speed_mps", "spacing_m")):
            ax.plot(tr["time_s"], tr[key], lw=1.0, label=label)
    axes[0].set_ylabel("acceleration (m/s²)")
    axes[1].set_ylabel("speed (m/s)")
    axes[2].set_ylabel("spacing (m)")
    axes[2].set_xlabel("time (s)")
    axes[2].axhline(0.0, color="red", lw=0.6, ls=":")
    axes[0].legend(loc="upper right", fontsize=8, ncol=2)
    axes[0].set_title("Closed loop on the test split")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def plot_rdc(plt, folder, runs, derivative, out):
    keys = [f"dadv_{derivative}", f"dads_{derivative}", f"dadr_{derivative}"]
    learned = [r for r in runs if r.get("seed") is not None] or runs
    fig, axes = plt.subplots(len(learned), 2, figsize=(10, 3.6 * len(learned)), squeeze=False)
    for row, r in zip(axes, learned):
        d = read_csv(os.path.join(folder, r["rdc_file"]), keys)
        dv, ds, dr = d[keys[0]], d[keys[1]], d[keys[2]]
        bad = [v > 0 or s < 0 or q < 0 for v, s, q in zip(dv, ds, dr)]
        for ax, y, name in ((row[0], ds, "da/ds (1/s²)"), (row[1], dr, "da/dr (1/s)")):
            ok_x = [x for x, b in zip(dv, bad) if not b]
            ok_y = [v for v, b in zip(y, bad) if not b]
            bad_x = [x for x, b in zip(dv, bad) if b]
            bad_y = [v for v, b in zip(y, bad) if b]
            ax.scatter(ok_x, ok_y, s=5, color="tab:blue", alpha=0.5, label="rational")
            ax.scatter(bad_x, bad_y, s=5, color="red", alpha=0.7, label="violates an RDC")
            ax.axvline(0.0, color="black", lw=0.6)
            ax.axhline(0.0, color="black", lw=0.6)
            ax.set_xlabel("da/dv (1/s)")
            ax.set_ylabel(name)
            ax.grid(alpha=0.3)
        share = 100.0 * sum(bad) / len(bad)
        row[0].set_title(f"{r['id']}: {share:.1f}% of {len(bad)} test points violate (derivative: {derivative})",
                         fontsize=9, loc="left")
        row[0].legend(loc="best", fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def plot_losses(plt, folder, runs, out):
    learned = [r for r in runs if r.get("seed") is not None]
    if not learned:
        return False
    terms = (("mse", "MSE (m²/s⁴)"), ("rdc_v", "RDC v: mean ReLU(da/dv)"), ("rdc_s", "RDC s: mean ReLU(-da/ds)"),
             ("rdc_r", "RDC r: mean ReLU(-da/dr)"))
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    for r in learned:
        path = os.path.join(folder, r["model_file"])
        try:
            with open(path) as f:
                history = json.load(f)["meta"]["history"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            fail(f"{path}: no training history in meta ({e})")
        if not history:
            fail(f"{path}: the training history is empty")
        epochs = [h["epoch"] for h in history]
        for ax, (key, title) in zip(axes.flat, terms):
            line = ax.plot(epochs, [h["train"][key] for h in history], lw=1.2, label=f"{r['id']} train")[0]
            ax.plot(epochs, [h["val"][key] for h in history], lw=1.0, ls="--", color=line.get_color(),
                    label=f"{r['id']} val")
            best = r.get("training", {}).get("best_epoch")
            if best:
                ax.axvline(best, color=line.get_color(), lw=0.5, ls=":")
            ax.set_title(title, fontsize=9)
    for ax in axes.flat:
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
        ax.set_yscale("symlog", linthresh=1e-6)  # the penalties are often exactly 0
        ax.set_ylim(bottom=0)
    axes[0][0].legend(fontsize=7)
    fig.suptitle("Loss per epoch (dotted: best epoch, whose weights are kept)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return True


def plot_all_seeds(plt, folder, doc, out):
    cols = ("time_s", "spacing_m", "true_spacing_m")
    models = []
    for r in doc["runs"]:
        if r.get("seed") is not None and r["model"] not in models:
            models.append(r["model"])
    if not models:
        return False
    fig, axes = plt.subplots(len(models), 1, figsize=(11, 2.6 * len(models)), sharex=True, squeeze=False)
    for ax, model in zip(axes[:, 0], models):
        truth_drawn = False
        for r in (x for x in doc["runs"] if x["model"] == model and x.get("seed") is not None):
            tr = read_csv(os.path.join(folder, r["trace_file"]), cols)
            if not truth_drawn:
                ax.plot(tr["time_s"], tr["true_spacing_m"], color="black", lw=1.6, label="truth")
                truth_drawn = True
            cl = r["test"]
            label = f"seed {r['seed']}: {cl['cl_spacing_rmse']:.2f} m" + (" (crash)" if cl.get("crash") else "")
            ax.plot(tr["time_s"], tr["spacing_m"], lw=0.9, label=label)
        ax.axhline(0.0, color="red", lw=0.6, ls=":")
        ax.set_ylabel(f"{model}\nspacing (m)")
        ax.legend(loc="upper right", fontsize=7, ncol=3)
        ax.grid(alpha=0.3)
    axes[0, 0].set_title("Closed-loop spacing on the test split, every seed (RMSE in the legend)")
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return True


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dir", help="--out folder of racer-train compare")
    ap.add_argument("--seed", type=int, default=0, help="which seed's learned models to plot (default 0)")
    ap.add_argument("--out-dir", help="where to write the PNGs (default DIR/plots)")
    ap.add_argument("--derivative", choices=("phy", "total", "window", "all"), default="all",
                    help="RDC derivative of the scatter plots: phy (the one RACER penalises), total, window,\n"
                         "or all (default: one figure each)")
    args = ap.parse_args()

    doc = load_compare(args.dir)
    runs = selected_runs(doc, args.seed)
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        fail("matplotlib is missing: apt-get install python3-matplotlib")
    out_dir = args.out_dir or os.path.join(args.dir, "plots")
    os.makedirs(out_dir, exist_ok=True)
    written = []
    p = os.path.join(out_dir, f"closed_loop_seed{args.seed}.png")
    plot_closed_loop(plt, args.dir, runs, p)
    written.append(p)
    for how in ("phy", "total", "window") if args.derivative == "all" else (args.derivative,):
        p = os.path.join(out_dir, f"rdc_{how}_seed{args.seed}.png")
        plot_rdc(plt, args.dir, runs, how, p)
        written.append(p)
    p = os.path.join(out_dir, f"loss_seed{args.seed}.png")
    if plot_losses(plt, args.dir, runs, p):
        written.append(p)
    p = os.path.join(out_dir, "spacing_all_seeds.png")
    if plot_all_seeds(plt, args.dir, doc, p):
        written.append(p)
    for p in written:
        print(p)


if __name__ == "__main__":
    main()
