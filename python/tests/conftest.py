"""Shared fixtures: a small data set and model files made by racer-train itself, once per session
(the tests compare Python with what those executables compute)."""

import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
BIN = pathlib.Path(os.environ.get("RACER_BIN", ROOT / "build" / "bin"))


def run(*args):
    """Runs a racer executable; returns its stdout, fails the test with its stderr."""
    exe = BIN / args[0]
    if not exe.exists():
        pytest.skip(f"{exe} is not built")
    p = subprocess.run([str(exe), *map(str, args[1:])], capture_output=True, text=True)
    if p.returncode != 0:
        pytest.fail(f"{' '.join(map(str, args))} exited {p.returncode}:\n{p.stderr}\n{p.stdout}")
    return p.stdout


@pytest.fixture(scope="session")
def work(tmp_path_factory):
    """synth data (300 s per gap setting), an OVRV and an ACC law calibrated on it, and tiny networks:
    racer (a window kind, blended with its car's law), racer-s (streaming, blended) and nn without
    a blend (fed through its envelope, and not rational)."""
    d = tmp_path_factory.mktemp("racer")
    run("racer-train", "synth", "--out", d / "data", "--duration", 300)
    data = d / "data" / "synth_min_gap.csv"
    run("racer-train", "calibrate", data, "--model", "ovrv", "--objective", "accel", "--save-dir", d / "models")
    run("racer-train", "calibrate", data, "--model", "acc", "--objective", "accel", "--save-dir", d / "models")
    tiny = ["--layers", 1, "--hidden", 6, "--seq", 4, "--epochs", 2, "--seed", 0]
    for kind, extra in (("racer", []), ("racer-s", []), ("nn", ["--no-blend"])):
        run("racer-train", "train", data, "--model", kind, *tiny, *extra, "--out", d / "models" / f"{kind}.json")
    return d
