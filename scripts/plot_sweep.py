#!/usr/bin/python3
"""Plots of a racer-sumo sweep folder: each metric against penetration, one line per model with its
95 % CI band (from aggregate.csv), fuel by role against penetration (one figure per scenario: all,
equipped and human vehicles, one colour per model), and time-space diagrams of the kept trajectories.

    /usr/bin/python3 scripts/plot_sweep.py SWEEP_DIR      # writes SWEEP_DIR/plots/*.png
"""
import csv
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

LABELS = {
    "throughput_veh_h": "throughput at the loop (veh/h)",
    "max_flow_veh_h": "max 60 s flow (veh/h)",
    "mean_speed_mps": "mean speed (m/s)",
    "speed_sd_mps": "speed standard deviation (m/s)",
    "stop_share": "share of time stopped",
    "stops_per_vehicle": "stops per vehicle",
    "amplification": "disturbance amplification (equipped)",
    "max_amplification": "worst link amplification",
    "collisions": "collisions",
    "min_ttc_s": "minimum TTC (s, capped at 60)",
    "min_gap_m": "minimum gap (m)",
    "fallbacks": "safety fallbacks",
    "fuel_l_100km": "fuel, all vehicles (l/100 km)",
    "fuel_l_100km_equipped": "fuel, equipped vehicles (l/100 km)",
    "fuel_l_100km_human": "fuel, human drivers (l/100 km)",
    "co2_g_km": "CO2, all vehicles (g/km)",
    "co2_g_km_equipped": "CO2, equipped vehicles (g/km)",
    "co2_g_km_human": "CO2, human drivers (g/km)",
}

FUEL_BY_ROLE = [("fuel_l_100km", "all"), ("fuel_l_100km_equipped", "equipped"), ("fuel_l_100km_human", "human")]


def number(text):
    try:
        x = float(text)
    except ValueError:
        return math.nan
    return x


def series(rows, scenario, model, metric):
    """(penetration, mean, ci95) of one model's metric, sorted, runs with a value only."""
    pts = sorted(
        (int(r["penetration"]), number(r[metric + "_mean"]), number(r[metric + "_ci95"]))
        for r in rows
        if r["scenario"] == scenario and r["model"] == model and int(r["runs"]) > 0
    )
    return [p for p in pts if math.isfinite(p[1])]


def draw_series(ax, pts, label, alpha, markersize=None):
    """The mean as a line and its 95 % CI as a band; False when there is nothing to draw."""
    if not pts:
        return False
    x = [p[0] for p in pts]
    y = [p[1] for p in pts]
    ci = [p[2] if math.isfinite(p[2]) else 0.0 for p in pts]
    (line,) = ax.plot(x, y, marker="o", markersize=markersize, label=label)
    ax.fill_between(x, [a - b for a, b in zip(y, ci)], [a + b for a, b in zip(y, ci)],
                    color=line.get_color(), alpha=alpha, linewidth=0)
    return True


def plot_metrics(folder, out):
    with open(os.path.join(folder, "aggregate.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return 0
    metrics = [k[: -len("_mean")] for k in rows[0] if k.endswith("_mean")]
    scenarios = sorted({r["scenario"] for r in rows})
    models = list(dict.fromkeys(r["model"] for r in rows))
    written = 0
    for sc in scenarios:
        for metric in metrics:
            fig, ax = plt.subplots(figsize=(6, 4))
            for model in models:
                draw_series(ax, series(rows, sc, model, metric), model, alpha=0.2)
            if metric == "amplification":
                ax.axhline(1.0, color="grey", linewidth=0.8, linestyle="--")
            ax.set_xlabel("penetration (% equipped)")
            ax.set_ylabel(LABELS.get(metric, metric))
            ax.set_title(f"{sc}: {LABELS.get(metric, metric)}")
            ax.grid(alpha=0.3)
            if ax.get_lines():
                ax.legend(fontsize=8)
            fig.tight_layout()
            fig.savefig(os.path.join(out, f"{sc}_{metric}.png"), dpi=110)
            plt.close(fig)
            written += 1
    return written


def plot_fuel_by_role(folder, out):
    """Fuel against penetration, one panel per role (all, equipped, human), one line per model."""
    with open(os.path.join(folder, "aggregate.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or "fuel_l_100km_mean" not in rows[0]:
        return 0
    written = 0
    models = list(dict.fromkeys(r["model"] for r in rows))
    for sc in sorted({r["scenario"] for r in rows}):
        fig, axes = plt.subplots(1, len(FUEL_BY_ROLE), figsize=(12, 3.8), sharex=True, sharey=True)
        drawn = False
        for ax, (metric, role) in zip(axes, FUEL_BY_ROLE):
            for model in models:
                drawn |= draw_series(ax, series(rows, sc, model, metric), model, alpha=0.15, markersize=3)
            ax.set_title(f"{role} vehicles")
            ax.set_xlabel("penetration (% equipped)")
            ax.grid(alpha=0.3)
        if not drawn:
            plt.close(fig)
            continue
        axes[0].set_ylabel("fuel (l/100 km, SUMO's emission model)")
        axes[0].legend(fontsize=8)
        fig.suptitle(f"{sc}: fuel by role, mean and 95 % CI over seeds")
        fig.tight_layout()
        fig.savefig(os.path.join(out, f"{sc}_fuel_by_role.png"), dpi=110)
        plt.close(fig)
        written += 1
    return written


def plot_time_space(folder, out):
    tdir = os.path.join(folder, "trajectories")
    if not os.path.isdir(tdir):
        return 0
    written = 0
    for name in sorted(os.listdir(tdir)):
        if not name.endswith(".csv"):
            continue
        series = {}
        with open(os.path.join(tdir, name), newline="") as f:
            for r in csv.DictReader(f):
                if not r["position_m"] or not r["speed_mps"]:
                    continue
                s = series.setdefault(r["vehicle"], ([], [], [], r["role"]))
                s[0].append(float(r["time_s"]))
                s[1].append(float(r["position_m"]))
                s[2].append(float(r["speed_mps"]))
        if not series:
            continue
        ring = name.startswith("ring")
        lap = None
        if ring:  # wrap positions onto one lap: the largest start position bounds the lap length
            lap = max(v[1][0] for v in series.values()) + 1.0
        fig, ax = plt.subplots(figsize=(7, 4.5))
        sc = None
        for vid, (t, x, v, role) in series.items():
            xs = [p % lap for p in x] if lap else x
            step = max(1, len(t) // 600)
            sc = ax.scatter(t[::step], xs[::step], c=v[::step], s=1.5 if role == "human" else 3,
                            cmap="viridis", vmin=0, vmax=30, marker="o" if role == "human" else "s")
        if sc is not None:
            fig.colorbar(sc, ax=ax, label="speed (m/s)")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("position on the lap (m)" if ring else "position (m)")
        ax.set_title(name[:-4] + " (squares: equipped, dots: human)")
        fig.tight_layout()
        fig.savefig(os.path.join(out, "tsd_" + name[:-4] + ".png"), dpi=110)
        plt.close(fig)
        written += 1
    return written


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    folder = sys.argv[1]
    out = os.path.join(folder, "plots")
    os.makedirs(out, exist_ok=True)
    n = plot_metrics(folder, out)
    f = plot_fuel_by_role(folder, out)
    m = plot_time_space(folder, out)
    print(f"wrote {n} metric plots, {f} fuel-by-role plots and {m} time-space diagrams to {out}")


if __name__ == "__main__":
    main()
