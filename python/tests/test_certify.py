"""racer.certify: the C++ certifier's verdicts, as racer-train certify --json writes them."""

import json

import numpy as np
import pytest

import racer
from conftest import run


def test_physical_laws_are_proved(work):
    for name in ("ovrv_accel", "acc_accel"):
        m = racer.load(work / "models" / f"{name}.json")
        c = racer.certify(m, budget_s=5)
        assert c["all_proved"], c
        assert {v["constraint"] for v in c["verdicts"]} == {"da/dv<=0", "da/ds>=0", "da/dr>=0"}
        assert all(v["status"] == "proved" and v["counterexample"] is None for v in c["verdicts"])
        assert c["box"] == m.runtime_box


def test_same_verdicts_as_the_cli(work):
    path = work / "models" / "ovrv_accel.json"
    out = work / "certify_ovrv.json"
    run("racer-train", "certify", path, "--budget", 5, "--box", "s=2:60,v=1:30", "--json", out)
    cli = json.loads(out.read_text())
    py = racer.certify(racer.load(path), box={"s": (2, 60), "v": (1.0, 30.0)}, budget_s=5)
    assert py["box"] == {"s": (2.0, 60.0), "v": (1.0, 30.0), "r": tuple(cli["box"]["r"])}
    strip = lambda vs: [(v["constraint"], v["derivative"], v["status"], v["bound"]) for v in vs]
    assert strip(py["verdicts"]) == strip(cli["verdicts"])
    assert py["claim"] == cli["claim"] and py["model"]["kind"] == cli["model"]["kind"]


def test_unconstrained_network_is_refuted_with_a_counterexample(work):
    m = racer.load(work / "models" / "nn.json")
    c = racer.certify(m, budget_s=10, seed=0)
    assert not c["all_proved"]
    refuted = [v for v in c["verdicts"] if v["status"] == "refuted"]
    assert refuted, c["verdicts"]
    for v in refuted:
        ce = v["counterexample"]
        w = ce["window"]
        assert isinstance(w, np.ndarray) and w.shape == (m.history_length, 3)
        # The window's last row is the counterexample's current state (vl = v + r).
        np.testing.assert_allclose(w[-1], [ce["s"], ce["v"], ce["v"] + ce["r"]], rtol=0, atol=1e-9)
        assert ce["fd_agrees"]
        # The C++ confirmation is a central difference of the double runtime with the current row
        # moved (certify/counterexample_search.cpp: v and vl together for da/dv, vl alone for
        # da/dr): the same difference of Python's double-precision accelerations gives its number.
        if v["derivative"] != "total":
            continue
        coord = v["constraint"][4]  # "da/dv<=0" -> "v"
        d = racer.load(work / "models" / "nn.json", precision="double")
        h = 1e-3

        def a_at(step):
            x = w.copy()
            x[-1, {"s": [0], "v": [1, 2], "r": [2]}[coord]] += step
            return d.acceleration(x[-1, 0], x[-1, 1], x[-1, 2], history=x[None])[0]

        fd = (a_at(h) - a_at(-h)) / (2 * h)
        assert fd > 0 if coord == "v" else fd < 0, (v["constraint"], fd, ce)
        assert abs(fd - ce["fd_derivative"]) <= 1e-9, (fd, ce["fd_derivative"])


def test_rational_by_construction_network(work):
    c = racer.certify(racer.load(work / "models" / "racer-s.json"), budget_s=10)
    assert all(v["status"] != "refuted" for v in c["verdicts"]), c["verdicts"]
    assert c["fp32_path"]["status"] in ("proved", "not_claimed")
