#!/usr/bin/env python3
"""Steps per second of racer.sumo.Controller in a Python loop over SUMO's Python libsumo, next to
`racer-sumo run` (C++ over SUMO's C++ libsumo) driving the same cars, and SUMO alone in each, at
N = 100 and 1000 controlled vehicles. Side by side in one run, interleaved over --rounds, medians.

The road: a straight 3-lane motorway, 40 km, every one of the N vehicles of vType "acc" (SUMO's
Krauss) in the network from t = 0 (placed 60 m apart per lane at 25 m/s), each driven by the model.
The Python loops run on run's own SUMO command line (metrics.json sumo_args), so the simulation is
the same; only the loop's wall time is timed (SUMO's start and the model load excluded), as run's
metrics.json wall_time_s is.

    /usr/bin/python3 bench/bench_python_controller.py [--vehicles 100,1000] [--steps 300] [--rounds 3]
        [--model M.json] [--bin build/bin] [--keep DIR (the bench's files there are replaced)]
Without --model it trains a racer-s (2x64, one epoch: the speed is the weights', not the fit's) on
racer-train synth data. Needs build/python (PYTHONPATH is set here), sumo, netconvert and Python's
libsumo.
"""

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]


def sh(*args, **kw):
    p = subprocess.run([str(a) for a in args], capture_output=True, text=True, **kw)
    if p.returncode != 0:
        sys.exit(f"bench_python_controller: {' '.join(map(str, args))} exited {p.returncode}:\n{p.stderr[-2000:]}")
    return p.stdout


def make_road(d, n):
    """The N-vehicle motorway as a SUMO scenario in d; returns its .sumocfg."""
    d.mkdir(parents=True, exist_ok=True)
    (d / "road.nod.xml").write_text('<nodes><node id="a" x="0" y="0"/><node id="b" x="40000" y="0"/></nodes>\n')
    (d / "road.edg.xml").write_text('<edges><edge id="e" from="a" to="b" numLanes="3" speed="33.33"/></edges>\n')
    sh("netconvert", "-n", d / "road.nod.xml", "-e", d / "road.edg.xml", "-o", d / "road.net.xml", "--no-turnarounds")
    lanes, gap = 3, 60.0
    rows = ['<routes>', '  <vType id="acc" length="5" minGap="2.5" accel="2.6" decel="4.5" sigma="0.5"/>',
            '  <route id="r" edges="e"/>']
    for i in range(n):
        pos = 39000.0 - gap * (i // lanes)
        rows.append(f'  <vehicle id="v{i}" type="acc" route="r" depart="0" departLane="{i % lanes}" '
                    f'departPos="{pos:.1f}" departSpeed="25"/>')
    rows.append('</routes>')
    (d / "road.rou.xml").write_text("\n".join(rows) + "\n")
    (d / "road.sumocfg").write_text('<configuration><input><net-file value="road.net.xml"/>'
                                    '<route-files value="road.rou.xml"/></input>'
                                    '<processing><max-depart-delay value="0"/></processing></configuration>\n')
    return d / "road.sumocfg"


def racer_run(binary, cfg, out, steps, model=None):
    args = [binary / "racer-sumo", "run", "--sumocfg", cfg, "--end", f"{steps * 0.1:.1f}", "--step-length", "0.1",
            "--out", out, "--force"]
    if model:
        args += ["--control", f"acc={model}"]
    sh(*args)
    return json.loads((out / "metrics.json").read_text())


def python_loop(args, steps, model=None):
    import libsumo
    import racer.sumo
    libsumo.start(["sumo", *args, "--no-warnings", "true"])
    try:
        ctl = racer.sumo.Controller(libsumo, {"acc": str(model)}) if model else None
        t0 = time.perf_counter()
        for _ in range(steps):
            libsumo.simulationStep()
            if ctl:
                ctl.step()
        wall = time.perf_counter() - t0
        driven = ctl.metrics()["controlled_vehicles"] if ctl else 0
    finally:
        libsumo.close()
    return wall, driven


def default_model(binary, d):
    sh(binary / "racer-train", "synth", "--out", d / "data", "--duration", "300", "--force")
    m = d / "racer-s.json"
    sh(binary / "racer-train", "train", d / "data" / "synth_min_gap.csv", "--model", "racer-s", "--epochs", "1",
       "--threads", "1", "--out", m, "--force")
    return m


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", default="100,1000")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--model")
    ap.add_argument("--bin", default=str(ROOT / "build" / "bin"))
    ap.add_argument("--keep", help="write the scenarios, the model and the runs here instead of a temporary folder "
                                   "(the bench's own files there are replaced on the next run)")
    a = ap.parse_args()
    binary = pathlib.Path(a.bin)
    sys.path.insert(0, str(binary.parent / "python"))
    os.environ.setdefault("SUMO_HOME", "/usr/share/sumo")
    try:
        import libsumo  # noqa: F401
        import racer.sumo  # noqa: F401
    except ImportError as e:
        sys.exit(f"bench_python_controller: {e} (build racer's Python module; Debian's sumo-tools has libsumo)")
    work = pathlib.Path(a.keep) if a.keep else pathlib.Path(tempfile.mkdtemp(prefix="racer_bench_py_"))
    model = pathlib.Path(a.model) if a.model else default_model(binary, work)
    print(f"model {model}; {a.steps} steps of 0.1 s; median of {a.rounds} rounds, interleaved; load average "
          f"{os.getloadavg()[0]:.1f}")
    header = ("N", "SUMO alone (C++)", "racer-sumo run", "SUMO alone (Python libsumo)", "Python controller",
              "controller / run", "Python SUMO / C++ SUMO")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for n in (int(x) for x in a.vehicles.split(",")):
        cfg = make_road(work / f"road_{n}", n)
        t = {k: [] for k in ("cpp_alone", "cpp_run", "py_alone", "py_ctl")}
        for _ in range(a.rounds):
            m0 = racer_run(binary, cfg, work / f"alone_{n}", a.steps)
            t["cpp_alone"].append(m0["wall_time_s"])
            m1 = racer_run(binary, cfg, work / f"run_{n}", a.steps, model)
            t["cpp_run"].append(m1["wall_time_s"])
            args = m1["sumo_args"]
            t["py_alone"].append(python_loop(args, a.steps)[0])
            wall, driven = python_loop(args, a.steps, model)
            t["py_ctl"].append(wall)
            if driven != m1["controlled_vehicles"]:
                sys.exit(f"bench_python_controller: the Python controller drove {driven} vehicles, run {m1['controlled_vehicles']}")
        sps = {k: a.steps / statistics.median(v) for k, v in t.items()}
        print(f"| {n} | {sps['cpp_alone']:.0f} steps/s | {sps['cpp_run']:.0f} | {sps['py_alone']:.0f} | {sps['py_ctl']:.0f} | "
              f"{sps['py_ctl'] / sps['cpp_run']:.2f}x | {sps['py_alone'] / sps['cpp_alone']:.2f}x |")
    # What the columns mean for the controller's own cost: per vehicle-step, over SUMO alone in
    # the same language.
    print("controller / run: the Python controller's steps/s over racer-sumo run's; Python SUMO / C++ SUMO: what the "
          "same SUMO costs through Python's libsumo (SUMO's build) against the C++ library racer-sumo links")


if __name__ == "__main__":
    main()
