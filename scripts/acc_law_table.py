#!/usr/bin/python3
"""The per-car ACC-law study (issue 23): its groups and its table (scripts/acc_law_study.sh).

  acc_law_table.py groups DATA_DIR      one line per group, tab-separated:
                                        id, car, setting, train files, test files (comma lists)
  acc_law_table.py table OUT DATA_DIR   reads OUT/groups/*/ (the calibrate --json outputs) and
                                        writes OUT/acc_law.md and OUT/acc_law.json

Debian's python3 only (no third-party modules). The grouping and hold-out rule is the one
documented in scripts/acc_law_study.sh's header; it lives here so there is one copy of it.
"""
import csv
import json
import math
import os
import re
import sys
from collections import defaultdict

MIN_RUNS = 4          # ZalaZone car x gap setting groups with at least this many runs
TWO_TEST_RUNS = 10    # groups with at least this many runs hold out their two last runs, else one
ASTA_CARS = (2, 3, 4, 5)


def run_key(run):
    """'dynamic_part7' -> (0, 7), 'handling_part12' -> (1, 12): dynamic runs first, then by number."""
    m = re.fullmatch(r"(dynamic|handling)_part(\d+)", run)
    if not m:
        raise SystemExit(f"acc_law_table.py: unexpected run name {run!r} in index.csv")
    return (0 if m.group(1) == "dynamic" else 1, int(m.group(2)))


def read_index(data_dir):
    with open(os.path.join(data_dir, "index.csv"), newline="") as f:
        return list(csv.DictReader(f))


def groups(data_dir):
    rows = read_index(data_dir)
    out = []
    zala = defaultdict(lambda: defaultdict(list))
    for r in rows:
        if r["dataset"] == "openacc_zalazone" and r["kind"] == "pair":
            zala[(r["follower"], r["setting"])][r["run"]].append(r["file"])
    for (car, setting) in sorted(zala):
        runs = zala[(car, setting)]
        if len(runs) < MIN_RUNS:
            continue
        order = sorted(runs, key=run_key)
        n_test = 2 if len(order) >= TWO_TEST_RUNS else 1
        test_runs, train_runs = order[-n_test:], order[:-n_test]
        train = [f for run in train_runs for f in sorted(runs[run])]
        test = [f for run in test_runs for f in sorted(runs[run])]
        out.append((f"zala_{car}_{setting}", car, setting, train, test))
    asta = {}
    for r in rows:
        if r["dataset"] == "openacc_astazero":
            m = re.search(r"asta_p(\d+)_pos\d+_car(\d+)\.csv$", r["file"])
            asta[(int(m.group(2)), int(m.group(1)))] = r["file"]
    for car in ASTA_CARS:
        for tr, te in ((7, 8), (8, 7)):
            if (car, tr) in asta and (car, te) in asta:
                out.append((f"asta_car{car}_train_p{tr}", f"asta_car{car}", f"p{tr}->p{te}",
                            [asta[(car, tr)]], [asta[(car, te)]]))
    return out


def load(path):
    with open(path) as f:
        return json.load(f)


def result(doc, model, objective):
    for r in doc["results"]:
        c = r["calibration"]
        if c["model"] == model and c["objective"] == objective:
            return r
    raise KeyError(f"no {model}/{objective} result")


def per_test_file(res):
    """[(file name, cl_spacing_rmse, crash, crash_time_s, min spacing)] of every test file."""
    t = res["metrics"]["test"]
    files = t.get("per_file", [t])
    return [(os.path.basename(x["source"]), x["cl_spacing_rmse"], bool(x["crash"]), x.get("crash_time_s"),
             x.get("cl_min_spacing")) for x in files]


def on_bounds(calib, tol=1e-3):
    """The calibrated parameters sitting on a bound of their box: ['T=lo', 's0=hi', ...]."""
    hits = []
    for name, b in calib["bounds"].items():
        if isinstance(b, dict):  # fixed
            continue
        lo, hi = b
        x = calib["params"][name]
        span = max(hi - lo, 1e-12)
        if abs(x - lo) <= tol * span:
            hits.append(f"{name}=lo")
        elif abs(x - hi) <= tol * span:
            hits.append(f"{name}=hi")
    return hits


def lam2(alpha, beta, T):
    """String stability of the linearised law a = alpha (s - s0 - T v) + beta (vl - v):
    G(jw) = (beta jw + alpha) / (-w^2 + (beta + alpha T) jw + alpha); |G| <= 1 for all w iff
    (beta + alpha T)^2 - beta^2 - 2 alpha >= 0, i.e. (alpha > 0) lambda2 = alpha T^2 + 2 beta T - 2 >= 0."""
    return alpha * T * T + 2 * beta * T - 2


def speeds_and_gaps(data_dir, files, v_min=5.0):
    """(v, s) of every row of the pair files with v > v_min m/s."""
    out = []
    for f in files:
        with open(os.path.join(data_dir, f), newline="") as fh:
            for r in csv.DictReader(fh):
                v = float(r["follower_speed_mps"])
                if v > v_min:
                    out.append((v, float(r["spacing_m"])))
    return out


def median(x):
    x = sorted(x)
    n = len(x)
    return float("nan") if n == 0 else (x[n // 2] if n % 2 else 0.5 * (x[n // 2 - 1] + x[n // 2]))


def fmt(x, nd=3):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{x:.{nd}f}"


def table(out_dir, data_dir):
    index = {r["file"]: r for r in read_index(data_dir)}
    rows = []
    for gid, car, setting, train, test in groups(data_dir):
        gdir = os.path.join(out_dir, "groups", gid)
        ovrv_p, acc_p = os.path.join(gdir, "ovrv.json"), os.path.join(gdir, "acc.json")
        if not (os.path.exists(ovrv_p) and os.path.exists(acc_p)):
            rows.append({"id": gid, "car": car, "setting": setting, "missing": True})
            continue
        ovrv, acc = load(ovrv_p), load(acc_p)
        ra, ot, oa = result(acc, "acc", "trajectory"), result(ovrv, "ovrv", "trajectory"), result(ovrv, "ovrv", "accel")
        p = ra["calibration"]["params"]
        train_rows = sum(int(index[f]["rows"]) for f in train)
        test_rows = sum(int(index[f]["rows"]) for f in test)
        thw = sorted(float(index[f]["thw_median_s"]) for f in train)
        v_mean = sum(float(index[f]["foll_v_mean"]) * int(index[f]["rows"]) for f in train) / train_rows
        vs = speeds_and_gaps(data_dir, train)
        thw_data = median(s_ / v for v, s_ in vs)
        thw_law = median((p["s0"] + p["T"] * v) / v for v, _ in vs)
        tests = {}
        for label, res in (("acc", ra), ("ovrv_trajectory", ot), ("ovrv_accel", oa)):
            tests[label] = [{"file": f, "cl_spacing_rmse": s, "crash": c, "crash_time_s": ct, "cl_min_spacing": ms}
                            for f, s, c, ct, ms in per_test_file(res)]
        op = ot["calibration"]["params"]
        rows.append({
            "id": gid, "car": car, "setting": setting,
            "train_files": [os.path.basename(f) for f in train], "test_files": [os.path.basename(f) for f in test],
            "train_runs": len({index[f]["run"] for f in train}), "test_runs": len({index[f]["run"] for f in test}),
            "train_rows": train_rows, "test_rows": test_rows,
            "acc_params": p, "acc_bounds": ra["calibration"]["bounds"], "acc_on_bounds": on_bounds(ra["calibration"]),
            "acc_fit_rmse_m": ra["calibration"]["rmse"], "acc_seconds": ra["calibration"]["seconds"],
            "lambda2": lam2(p["k_s"], p["k_v"], p["T"]),
            "lambda2_ca": lam2(p["k_s"] + p["k_ca_s"], p["k_v"] + p["k_ca_v"], p["T"]),
            "eq_time_gap_at_v_mean_s": p["T"] + p["s0"] / v_mean, "train_v_mean": v_mean,
            "time_gap_train_rows_v_gt_5": {"data_median_s_over_v": thw_data,
                                           "law_median_s0_plus_T_v_over_v": thw_law, "rows": len(vs)},
            "thw_median_s_train_runs": {"min": thw[0], "median": thw[len(thw) // 2], "max": thw[-1]},
            "ovrv_trajectory_params": op, "ovrv_accel_params": oa["calibration"]["params"],
            "ovrv_trajectory_lambda2": lam2(op["k1"], op["k2"], op["tau"]),
            "test": {k: {"pooled_cl_spacing_rmse": r["metrics"]["test"]["cl_spacing_rmse"],
                         "crash_any": bool(r["metrics"]["test"]["crash"]), "per_file": tests[k]}
                     for k, r in (("acc", ra), ("ovrv_trajectory", ot), ("ovrv_accel", oa))},
            # the acceptance: no ACC crash on a held-out run where OVRV has none (each OVRV fit apart)
            "acc_crash_where_ovrv_trajectory_none": [a["file"] for a, b in zip(tests["acc"], tests["ovrv_trajectory"])
                                                     if a["crash"] and not b["crash"]],
            "acc_crash_where_ovrv_accel_none": [a["file"] for a, c in zip(tests["acc"], tests["ovrv_accel"])
                                                if a["crash"] and not c["crash"]],
        })
    with open(os.path.join(out_dir, "acc_law.json.tmp"), "w") as f:
        json.dump({"groups": rows}, f, indent=1)
    os.replace(os.path.join(out_dir, "acc_law.json.tmp"), os.path.join(out_dir, "acc_law.json"))

    md = []
    md.append("ACC law (`--model acc --objective trajectory`) per group, fitted on the train runs together; "
              "λ₂ = k_s T² + 2 k_v T − 2 (≥ 0: the linearised gap law is string stable), λ₂ᶜᵃ the same with "
              "the collision-avoidance gains added (k_s + k_ca_s, k_v + k_ca_v: the closing side); "
              "[box]: the plausibility bounds the fit was under (calibrate's `bounds`); "
              "rows: all rows of those files (calibrate fits on the first 90 % of each train file); "
              "time gap law / data: over the train rows with v > 5 m/s, the median of the law's equilibrium "
              "time gap (s0 + T v) / v at each row's speed and the median of the data's s / v; thw med: the "
              "median of the train runs' `thw_median_s` (index.csv); k_set = 0.4 fixed.\n")
    md.append("| car | set | train runs (rows) | test runs (rows) | T s [box] | s0 m [box] | k_s | k_v | k_ca_s | k_ca_v | "
              "v_set | a_max | b_max | λ₂ | λ₂ᶜᵃ | time gap law / data s | thw med s | on bound |")
    md.append("|" + "---|" * 18)
    for r in rows:
        if r.get("missing"):
            md.append(f"| {r['car']} | {r['setting']} | (not run) |" + " |" * 15)
            continue
        p, b = r["acc_params"], r["acc_bounds"]
        md.append(f"| {r['car']} | {r['setting']} | {r['train_runs']} ({r['train_rows']}) | "
                  f"{', '.join(f.replace('.csv', '') for f in r['test_files'])} ({r['test_rows']}) | "
                  f"{fmt(p['T'], 2)} [{fmt(b['T'][0], 2)}, {fmt(b['T'][1], 2)}] | "
                  f"{fmt(p['s0'], 2)} [{fmt(b['s0'][0], 1)}, {fmt(b['s0'][1], 1)}] | {fmt(p['k_s'], 3)} | {fmt(p['k_v'], 3)} | "
                  f"{fmt(p['k_ca_s'], 3)} | {fmt(p['k_ca_v'], 3)} | {fmt(p['v_set'], 1)} | {fmt(p['a_max'], 2)} | "
                  f"{fmt(p['b_max'], 2)} | {fmt(r['lambda2'], 2)} | {fmt(r['lambda2_ca'], 2)} | "
                  f"{fmt(r['time_gap_train_rows_v_gt_5']['law_median_s0_plus_T_v_over_v'], 2)} / "
                  f"{fmt(r['time_gap_train_rows_v_gt_5']['data_median_s_over_v'], 2)} | "
                  f"{fmt(r['thw_median_s_train_runs']['median'], 2)} | "
                  f"{' '.join(r['acc_on_bounds']) or '–'} |")
    md.append("")
    md.append("Held out: closed-loop spacing RMSE (m) on every test run's rows (each its own closed loop from its "
              "true initial state; pooled over the test files), and crashes (test files whose closed loop "
              "reached s ≤ 0) of the ACC law, OVRV (trajectory) and OVRV (accel).\n")
    md.append("| car | set | CL s RMSE ACC | OVRV-traj | OVRV-accel | crashes ACC / OVRV-t / OVRV-a | "
              "ACC crash where OVRV-t none | ACC crash where OVRV-a none | per test file ACC / OVRV-t / OVRV-a (m) |")
    md.append("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if r.get("missing"):
            continue
        t = r["test"]
        n = len(t["acc"]["per_file"])
        crashes = " / ".join(f"{sum(x['crash'] for x in t[k]['per_file'])}/{n}"
                             for k in ("acc", "ovrv_trajectory", "ovrv_accel"))
        per = "; ".join(
            f"{a['file'].replace('.csv', '')}: {fmt(a['cl_spacing_rmse'], 2)}{'✗' if a['crash'] else ''} / "
            f"{fmt(b['cl_spacing_rmse'], 2)}{'✗' if b['crash'] else ''} / {fmt(c['cl_spacing_rmse'], 2)}"
            f"{'✗' if c['crash'] else ''}"
            for a, b, c in zip(t["acc"]["per_file"], t["ovrv_trajectory"]["per_file"], t["ovrv_accel"]["per_file"]))
        md.append(f"| {r['car']} | {r['setting']} | {fmt(t['acc']['pooled_cl_spacing_rmse'], 2)} | "
                  f"{fmt(t['ovrv_trajectory']['pooled_cl_spacing_rmse'], 2)} | "
                  f"{fmt(t['ovrv_accel']['pooled_cl_spacing_rmse'], 2)} | {crashes} | "
                  f"{', '.join(x.replace('.csv', '') for x in r['acc_crash_where_ovrv_trajectory_none']) or 'none'} | "
                  f"{', '.join(x.replace('.csv', '') for x in r['acc_crash_where_ovrv_accel_none']) or 'none'} | {per} |")
    md.append("")
    md.append("(✗: crash in that test file's closed loop.)")
    with open(os.path.join(out_dir, "acc_law.md.tmp"), "w") as f:
        f.write("\n".join(md) + "\n")
    os.replace(os.path.join(out_dir, "acc_law.md.tmp"), os.path.join(out_dir, "acc_law.md"))


def main(argv):
    if len(argv) >= 3 and argv[1] == "groups":
        for gid, car, setting, train, test in groups(argv[2]):
            print("\t".join([gid, car, setting, ",".join(train), ",".join(test)]))
    elif len(argv) >= 4 and argv[1] == "table":
        table(argv[2], argv[3])
    else:
        sys.stderr.write(__doc__)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
