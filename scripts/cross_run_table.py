#!/usr/bin/python3
"""The cross-run table of several leave-runs-out `racer-train compare` folders (one per car): closed-loop
spacing RMSE per held-out test run (mean +- sd over seeds, crashes counted), certify verdicts per model,
and the checks of issue 16 for racer-phys against the trajectory-calibrated OVRV and the best
unconstrained net (nn, pinn, racer).

Usage: /usr/bin/python3 scripts/cross_run_table.py DIR [DIR ...] [--labels A B ...] [--model racer-phys]
Each DIR is the --out folder of a compare run with --test-files; prints Markdown to stdout.
Needs only the Python standard library."""
import argparse
import json
import math
import os
import sys

UNCONSTRAINED = ("nn", "pinn", "racer")


def fail(msg):
    print(f"cross_run_table: error: {msg}", file=sys.stderr)
    sys.exit(2)


def load(folder):
    path = os.path.join(folder, "compare.json")
    if not os.path.isfile(path):
        fail(f"{path} not found (is {folder} the --out folder of a finished compare?)")
    try:
        with open(path) as f:
            doc = json.load(f)
    except (OSError, ValueError) as e:
        fail(f"{path}: not readable JSON ({e})")
    if doc.get("command") != "compare" or not isinstance(doc.get("runs"), list):
        fail(f"{path}: not a compare result")
    if not isinstance(doc.get("split"), dict) or doc["split"].get("protocol") != "leave-runs-out":
        fail(f"{path}: not a leave-runs-out comparison (run compare with --test-files)")
    return doc


def group(run):
    """ovrv runs by objective, learned runs by model."""
    return run["id"] if run["model"] == "ovrv" else run["model"]


def stats(xs):
    if not xs:
        return math.nan, math.nan
    m = sum(xs) / len(xs)
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1)) if len(xs) > 1 else math.nan
    return m, sd


def cell(m, sd, crashes, n):
    if math.isnan(m):
        return "-"
    text = f"{m:.2f}" + ("" if math.isnan(sd) else f" ± {sd:.2f}")
    if crashes:
        text += f" ({crashes}/{n} crashed)"
    return text


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dirs", nargs="+")
    ap.add_argument("--labels", nargs="*", default=None, help="one label per DIR (default: the folder name)")
    ap.add_argument("--model", default="racer-phys", help="the model the checks are about")
    args = ap.parse_args()
    labels = args.labels or [os.path.basename(os.path.normpath(d)) for d in args.dirs]
    if len(labels) != len(args.dirs):
        fail("give one --labels entry per folder")

    columns = []  # (label, test file stem)
    table = {}    # group -> column -> list of (rmse, crash)
    certs = {}    # group -> [proved, refuted, inconclusive, total]
    seeds = {}    # group -> set of seeds
    for folder, label in zip(args.dirs, labels):
        doc = load(folder)
        tests = [os.path.splitext(os.path.basename(t["source"]))[0] for t in doc["split"]["test"]]
        cols = [(label, t) for t in tests]
        columns += cols
        for run in doc["runs"]:
            g = group(run)
            per = run.get("test_per_file") or [run["test"]]
            if len(per) != len(cols):
                fail(f"{folder}: run {run['id']} has {len(per)} test files, the split {len(cols)}")
            for c, m in zip(cols, per):
                rmse = m.get("cl_spacing_rmse")
                table.setdefault(g, {}).setdefault(c, []).append(
                    (math.nan if rmse is None else rmse, bool(m.get("crash"))))
            if run.get("seed") is not None:
                seeds.setdefault(g, set()).add(run["seed"])
            c = certs.setdefault(g, [0, 0, 0, 0])
            if "certify" in run:
                c[3] += 1
                statuses = [v["status"] for v in run["certify"]["verdicts"]]
                if all(s == "proved" for s in statuses):
                    c[0] += 1
                elif any(s == "refuted" for s in statuses):
                    c[1] += 1
                else:
                    c[2] += 1

    known = ("ovrv_accel", "ovrv_trajectory", "nn", "pinn", "racer", "racer-past", "racer-m", "racer-mi", "racer-s",
             "racer-phys")
    order = [g for g in known if g in table] + sorted(g for g in table if g not in known)
    print("| model | seeds | " + " | ".join(f"{l} `{t}`" for l, t in columns) + " | mean | certify (all proved / refuted / ? of runs) |")
    print("|---|---|" + "---:|" * (len(columns) + 1) + "---|")
    means = {}
    for g in order:
        row, col_means = [], []
        for c in columns:
            xs = table[g].get(c, [])
            vals = [x for x, _ in xs if not math.isnan(x)]
            m, sd = stats(vals)
            col_means.append(m)
            row.append(cell(m, sd, sum(1 for _, cr in xs if cr), len(xs)))
        means[g] = col_means
        overall = sum(col_means) / len(col_means) if all(not math.isnan(x) for x in col_means) else math.nan
        p, r, q, n = certs.get(g, [0, 0, 0, 0])
        cert = f"{p} / {r} / {q} of {n}" if n else "-"
        ns = len(seeds.get(g, ())) or "-"
        print(f"| {g} | {ns} | " + " | ".join(row) + f" | {overall:.2f} | {cert} |")

    # The checks of the acceptance, for --model against ovrv_trajectory and the best unconstrained net.
    m = args.model
    if m not in means or "ovrv_trajectory" not in means:
        return
    print()
    phys, ovrv = means[m], means["ovrv_trajectory"]
    # A model that kept its physics scores bit for bit what that OVRV does (compare judges both on the
    # same rows); the mean of five equal floats can still differ from them in the last bit.
    at_or_below = sum(1 for a, b in zip(phys, ovrv) if a <= b * (1 + 1e-12))
    print(f"- {m} at or below the trajectory-calibrated OVRV on {at_or_below} of {len(phys)} test runs "
          f"({100.0 * at_or_below / len(phys):.0f} %; mean over seeds per run)")
    crash_where_ovrv_none = []
    for c in columns:
        ovrv_crash = any(cr for _, cr in table["ovrv_trajectory"].get(c, []))
        mine = sum(1 for _, cr in table[m].get(c, []) if cr)
        if mine and not ovrv_crash:
            crash_where_ovrv_none.append(f"{c[0]} {c[1]} ({mine})")
    print(f"- {m} crashes where that OVRV has none: " + (", ".join(crash_where_ovrv_none) or "none"))
    nets = [g for g in UNCONSTRAINED if g in means]
    if nets:
        avg = {g: sum(means[g]) / len(means[g]) for g in nets}
        best = min(avg, key=avg.get)
        mine = sum(phys) / len(phys)
        print(f"- mean over the test runs: {m} {mine:.3f} m, best unconstrained net ({best}) {avg[best]:.3f} m, "
              f"OVRV trajectory {sum(ovrv) / len(ovrv):.3f} m")


if __name__ == "__main__":
    main()
