"""racer.read_metrics / read_runs on racer-sumo's own outputs (skipped where racer-sumo is not
built), and on hand-made files for what a real run rarely shows (a sweep killed mid-row)."""

import math

import pytest

import racer
import racer.results
from conftest import BIN, run

pd = pytest.importorskip("pandas")


@pytest.fixture(scope="module")
def sumo_runs(work):
    if not (BIN / "racer-sumo").exists():
        pytest.skip("racer-sumo is not built")
    model = work / "models" / "ovrv_accel.json"
    platoon = work / "platoon"
    if not platoon.exists():
        run("racer-sumo", "platoon", "--model", model, "--vehicles", 3, "--duration", 40, "--out", platoon)
    sweep = work / "sweep"
    if not sweep.exists():
        run("racer-sumo", "sweep", "--model", f"ovrv={model}", "--no-sumo-acc", "--scenarios", "platoon",
            "--platoon-followers", 3, "--platoon-duration", 40, "--penetrations", "0,100", "--seeds", 1,
            "--jobs", 1, "--no-trajectories", "--plot-script", "none", "--out", sweep)
    return platoon, sweep


def test_read_metrics_of_a_platoon(sumo_runs):
    r = racer.read_metrics(sumo_runs[0])
    assert r["metrics"]["scenario"] == "platoon"
    assert r["summary"]["collisions"] == r["metrics"]["collisions"]
    v = r["vehicles"]
    assert isinstance(v, pd.DataFrame) and len(v) == 4 and "fuel_l_per_100km" in v.columns
    t = r["trajectory"]
    assert isinstance(t, pd.DataFrame) and set(t["vehicle"]) == set(v["vehicle"])
    assert t["speed_mps"].dtype.kind == "f"


def test_read_runs_of_a_sweep(sumo_runs):
    runs = racer.read_runs(sumo_runs[1])
    assert isinstance(runs, pd.DataFrame)
    assert sorted(runs["penetration"]) == [0, 100]
    assert list(runs.loc[runs["penetration"] == 100, "model"]) == ["ovrv"]  # (0 %: the sweep's "human" row)
    assert "min_gap_m" in runs.columns and runs["min_gap_m"].dtype.kind == "f"
    assert len(racer.read_runs(sumo_runs[1] / "runs.csv")) == 2


def test_truncated_row_is_left_out(tmp_path):
    (tmp_path / "runs.csv").write_text("config,scenario,model,penetration,seed,min_gap_m\n"
                                       "abc,ring,m,50,0,3.5\nabc,ring,m,100,0,")
    runs = racer.read_runs(tmp_path)
    assert list(runs["penetration"]) == [50]


def test_without_pandas(tmp_path, monkeypatch):
    monkeypatch.setattr(racer.results, "_pd", None)
    (tmp_path / "runs.csv").write_text("config,scenario,model,penetration,seed,min_gap_m\nabc,ring,m,50,0,\n")
    rows = racer.read_runs(tmp_path)
    assert rows[0]["scenario"] == "ring" and rows[0]["penetration"] == 50 and math.isnan(rows[0]["min_gap_m"])
    (tmp_path / "metrics.json").write_text('{"collisions": 0, "detector": {"flow_veh_per_h": 900}, "list": [1]}')
    (tmp_path / "vehicles.csv").write_text("vehicle,role,fuel_l\nf1,follower,0.5\n")
    r = racer.read_metrics(tmp_path)
    assert r["summary"] == {"collisions": 0, "detector.flow_veh_per_h": 900}
    assert r["vehicles"] == [{"vehicle": "f1", "role": "follower", "fuel_l": 0.5}] and r["trajectory"] is None


def test_bad_result_folders(tmp_path):
    with pytest.raises(racer.InputError, match="not a folder"):
        racer.read_metrics(tmp_path / "none")
    with pytest.raises(racer.InputError, match="metrics.json: no such file"):
        racer.read_metrics(tmp_path)
    (tmp_path / "metrics.json").write_text("{")
    with pytest.raises(racer.InputError, match="metrics.json:1: not valid JSON"):
        racer.read_metrics(tmp_path)
    (tmp_path / "runs.csv").write_text("a,b\n1,2\n")
    with pytest.raises(racer.InputError, match="not a racer-sumo sweep results file"):
        racer.read_runs(tmp_path)
    (tmp_path / "runs.csv").write_text("config,scenario,model,penetration,seed\nx,ring,m,1\n")
    with pytest.raises(racer.InputError, match=r"runs.csv:2: 4 fields, the header has 5"):
        racer.read_runs(tmp_path)
