"""racer.sumo.Controller in a 20-line TraCI loop against `racer-sumo run` on the same scenario:
the same SUMO (run's metrics.json sumo_args: its derived scenario, guards included, step, seed and
end), the same cars, so the trajectories agree to 1e-6 m and the driver layer's counts exactly.
SUMO's own ramp.sumocfg (tools/game, sumo-tools) with a share of its passenger cars on a blended
racer-s: a signal, merges, lane changes and SUMO's safe speed all act."""

import json
import os
import pathlib
import shutil

import pytest

import racer
import racer.sumo
from conftest import BIN, run

pd = pytest.importorskip("pandas")
libsumo = pytest.importorskip("libsumo", reason="SUMO's Python libsumo (Debian: sumo-tools / python3-libsumo)")

SUMO_HOME = pathlib.Path(os.environ.get("SUMO_HOME", "/usr/share/sumo"))
RAMP = SUMO_HOME / "tools" / "game" / "ramp.sumocfg"
END = 150.0
# Every driver-layer count metrics.json has for the run, which the controller must give alike.
SAME = ["controlled_vehicles", "controlled_steps", "drivers", "interventions", "safety_interventions", "handovers",
        "handover_share", "responsible_vehicle_steps", "signal_stops", "red_light_violations", "scheduled_stops",
        "model_calls", "fallbacks", "min_gap_m", "min_ttc_s", "hard_brakes", "free_road_share", "leader_changes",
        "own_command_share", "departed", "arrived", "departed_by_type", "teleports", "teleports_controlled"]


def _need_sumo():
    if not hasattr(racer._racer, "SumoController"):
        pytest.skip("racer was built without SUMO (-DRACER_WITH_SUMO=OFF)")
    if not (BIN / "racer-sumo").exists():
        pytest.skip("racer-sumo is not built")
    if not RAMP.exists() or shutil.which("sumo") is None:
        pytest.skip(f"SUMO's {RAMP} or the sumo binary is absent (sumo, sumo-tools)")


def _racer_run(out, model, safety, control="acc"):
    share = ["--share", 0.3, "--from-type", "passenger"] if control == "acc" else []
    run("racer-sumo", "run", "--sumocfg", RAMP, "--control", f"{control}={model}", *share,
        "--seed", 3, "--end", END, "--safety", safety, "--trajectory", "--out", out)
    return json.loads((out / "metrics.json").read_text())


def _sumo_args(metrics, out_dir):
    """run's SUMO command line, its outputs written elsewhere (so run's stay as they were)."""
    args = list(metrics["sumo_args"])
    for i, a in enumerate(args[:-1]):
        if a in ("--collision-output", "--tripinfo-output", "--error-log"):
            args[i + 1] = str(out_dir / pathlib.Path(args[i + 1]).name)
    return args


def _python_loop(traci, args, model, safety, control="acc", **kw):
    # What a user's script looks like: start SUMO, make the controller, step both.
    traci.start(["sumo", *args, "--no-warnings", "true"])  # (SUMO's warnings only: the same simulation)
    try:
        share = dict(share=0.3, from_type="passenger", seed=3) if control == "acc" else {}
        ctl = racer.sumo.Controller(traci, {control: str(model)}, safety=safety, record_trajectories=True, **share, **kw)
        while True:
            traci.simulationStep()
            ctl.step()
            if traci.simulation.getTime() >= END - 1e-9:
                break
        return ctl.metrics(), ctl.trajectories()
    finally:
        traci.close()


def _assert_close(a, b, where):
    if isinstance(b, dict):
        assert isinstance(a, dict) and a.keys() == b.keys(), where
        for k in b:
            _assert_close(a[k], b[k], f"{where}.{k}")
    elif isinstance(b, float):
        assert a == pytest.approx(b, rel=1e-12, abs=0), where
    else:
        assert a == b, where


def _assert_same(tmp_path, metrics, py_metrics, py_traj):
    ref = pd.read_csv(tmp_path / "run" / "trajectory.csv")
    assert len(ref) > 1000 and len(py_traj) == len(ref)
    both = ref.merge(py_traj, on=["time_s", "vehicle"], suffixes=("_run", "_py"))
    assert len(both) == len(ref)
    for col in ("position_m", "speed_mps", "gap_m", "leader_speed_mps"):
        diff = (both[col + "_run"] - both[col + "_py"]).abs()
        assert diff.max(skipna=True) <= 1e-6, col
        assert (both[col + "_run"].isna() == both[col + "_py"].isna()).all(), col
    assert (both["mode_run"] == both["mode_py"]).all()
    # Counts exactly; the few real numbers (min TTC, shares) to the last bits, since SUMO over a
    # socket is the sumo binary, not the libsumo library run links.
    for key in SAME:
        _assert_close(py_metrics[key], metrics[key], key)
    _assert_close(py_metrics["fleet"][0]["drivers"], metrics["fleet"][0]["drivers"], "fleet[0].drivers")
    if "penetration" in metrics:
        for key in ("candidates", "switched", "realised_share", "targets"):
            assert py_metrics["penetration"][key] == metrics["penetration"][key], key


@pytest.mark.parametrize("safety,subscriptions", [("sumo", None), ("off", None), ("sumo", True)])
def test_libsumo_loop_drives_as_racer_sumo_run(work, tmp_path, safety, subscriptions):
    _need_sumo()
    model = work / "models" / "racer-s.json"
    metrics = _racer_run(tmp_path / "run", model, safety)
    py_metrics, py_traj = _python_loop(libsumo, _sumo_args(metrics, tmp_path), model, safety, subscriptions=subscriptions)
    assert metrics["controlled_vehicles"] > 10
    if safety == "sumo":
        assert metrics["interventions"] > 0  # SUMO's safe speed bounded some commands: they must agree too
    _assert_same(tmp_path, metrics, py_metrics, py_traj)
    assert py_metrics["backend"] == "python:libsumo"
    # (ramp.sumocfg's own cars collide at its off-ramp's dead end, as in SUMO alone; with safety
    # off racer's may too: the same ones either way)
    assert py_metrics["collisions"] == metrics["collisions"]
    assert py_metrics["collisions_involving_controlled"] == metrics["collisions_involving_controlled"]


def test_traci_socket_loop_drives_as_racer_sumo_run(work, tmp_path):
    _need_sumo()
    traci = pytest.importorskip("traci")
    model = work / "models" / "acc_accel.json"
    metrics = _racer_run(tmp_path / "run", model, "sumo")
    py_metrics, py_traj = _python_loop(traci, _sumo_args(metrics, tmp_path), model, "sumo")
    _assert_same(tmp_path, metrics, py_metrics, py_traj)
    assert py_metrics["backend"] == "python:traci"


def test_teleports_are_driven_as_racer_sumo_run_drives_them(work, tmp_path):
    # ramp.sumocfg with SUMO teleporting a car stuck for 3 s (its off-ramp's dead end jams): the
    # controlled cars that teleport stay driven (off the road while in transit) as in run.
    _need_sumo()
    game = RAMP.parent
    cfg = tmp_path / "ramp_teleport.sumocfg"
    cfg.write_text(f"""<configuration>
  <input><net-file value="{game}/ramp/ramp.net.xml"/><route-files value="{game}/ramp/ramp.rou.xml"/></input>
  <time><begin value="0"/><end value="400"/></time>
  <processing><time-to-teleport value="3"/></processing>
</configuration>
""")
    model = work / "models" / "acc_accel.json"
    out = tmp_path / "run"
    run("racer-sumo", "run", "--sumocfg", cfg, "--control", f"passenger={model}", "--seed", 3, "--end", END, "--safety", "sumo",
        "--trajectory", "--out", out)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["teleports_controlled"] > 0
    py_metrics, py_traj = _python_loop(libsumo, _sumo_args(metrics, tmp_path), model, "sumo", control="passenger")
    _assert_same(tmp_path, metrics, py_metrics, py_traj)
    # A car in transit is off the road (not in getIDList) and still racer's: not taken for one
    # the script removed. Seen on the same scenario, longer (run's parity above need not meet one).
    libsumo.start(["sumo", "-c", str(cfg), "--step-length", "0.1", "--no-step-log", "true", "--no-warnings", "true",
                   "--tripinfo-output", str(tmp_path / "t.xml"), "--error-log", str(tmp_path / "l.txt")])
    try:
        ctl = racer.sumo.Controller(libsumo, {"passenger": str(model)})
        in_transit_seen, removed = 0, None
        while libsumo.simulation.getTime() < 200 - 1e-9:
            libsumo.simulationStep()
            ctl.step()
            visible = set(libsumo.vehicle.getIDList())
            for v in ctl.controlled():
                if v not in visible:
                    in_transit_seen += 1
                    if removed is None and in_transit_seen > 1:
                        removed = v  # the script removes a car mid-teleport: it leaves, nothing fails
                        libsumo.vehicle.remove(v)
        assert removed is not None and removed not in ctl.controlled()
    finally:
        libsumo.close()
    assert in_transit_seen > 1, "no controlled car was in a teleport's transit: the case is untested"


def test_a_scenario_type_driven_directly_as_racer_sumo_run_drives_it(work, tmp_path):
    # The README's form: control names a vType of the scenario (every passenger car), no share.
    _need_sumo()
    model = work / "models" / "racer-s.json"
    metrics = _racer_run(tmp_path / "run", model, "sumo", control="passenger")
    py_metrics, py_traj = _python_loop(libsumo, _sumo_args(metrics, tmp_path), model, "sumo", control="passenger")
    assert metrics["controlled_vehicles"] > 30 and "penetration" not in py_metrics
    _assert_same(tmp_path, metrics, py_metrics, py_traj)


def _start_ramp(tmp_path, *extra):
    libsumo.start(["sumo", "-c", str(RAMP), "--step-length", "0.1", "--no-step-log", "true", "--no-warnings", "true",
                   "--tripinfo-output", str(tmp_path / "trips.xml"), "--error-log", str(tmp_path / "log.txt"), *extra])


def test_the_scripts_own_removals_and_step_mistakes(work, tmp_path):
    _need_sumo()
    model = str(work / "models" / "acc_accel.json")
    _start_ramp(tmp_path)
    try:
        ctl = racer.sumo.Controller(libsumo, {"passenger": model})
        removed = None
        for _ in range(300):
            libsumo.simulationStep()
            ctl.step()
            if removed is None and len(ctl.controlled()) >= 3:
                removed = ctl.controlled()[0]
                libsumo.vehicle.remove(removed)  # the script's own: it leaves as if it had arrived
        assert removed is not None and removed not in ctl.controlled()
        m = ctl.metrics()
        assert m["arrived"] >= 1 and m["fleet"][0]["arrived"] >= 1
        with pytest.raises(racer.InputError, match="called twice") as e:
            ctl.step()
        assert e.value.field == "step"
        libsumo.simulationStep()
        libsumo.simulationStep()
        with pytest.raises(racer.InputError, match="not one 0.1 s step"):
            ctl.step()
    finally:
        libsumo.close()


def test_a_distribution_id_drives_nobody_and_says_so(work, tmp_path):
    _need_sumo()
    _start_ramp(tmp_path)
    try:
        # ramp.sumocfg's DEFAULT_VEHTYPE is a vTypeDistribution of truck and passenger: SUMO gives
        # every vehicle a member's id, so naming the distribution drives no one.
        ctl = racer.sumo.Controller(libsumo, {"DEFAULT_VEHTYPE": str(work / "models" / "acc_accel.json")})
        for _ in range(200):
            libsumo.simulationStep()
            ctl.step()
        m = ctl.metrics()
    finally:
        libsumo.close()
    assert m["controlled_vehicles"] == 0 and m["departed"] > 0
    assert any("DEFAULT_VEHTYPE" in w and "member" in w for w in m["warnings"])


def test_a_refused_controller_changes_nothing_in_sumo(work, tmp_path):
    _need_sumo()
    bad = tmp_path / "bad.json"
    bad.write_text('{"kind": "acc", "params": {}}')
    good = str(work / "models" / "acc_accel.json")
    _start_ramp(tmp_path)
    try:
        with pytest.raises(racer.InputError, match="bad.json"):
            racer.sumo.Controller(libsumo, {"acc": good, "passenger": str(bad)}, share=0.3, from_type="passenger")
        assert "acc" not in libsumo.vehicletype.getIDList()
        racer.sumo.Controller(libsumo, {"acc": good}, share=0.3, from_type="passenger")
        assert "acc" in libsumo.vehicletype.getIDList()
        # A second controller on the same SUMO: its target exists now, which the message says.
        with pytest.raises(racer.InputError, match="earlier racer.sumo.Controller"):
            racer.sumo.Controller(libsumo, {"acc": good}, share=0.3, from_type="passenger")
    finally:
        libsumo.close()


def test_guard_made_at_run_time_on_the_users_own_scenario(work, tmp_path):
    # The user's ramp.sumocfg as it is (no guard types in it): the controller copies the target's
    # guard and SUMO's safe speed bounds the commands through it.
    _need_sumo()
    out = tmp_path / "sumo"
    out.mkdir()
    libsumo.start(["sumo", "-c", str(RAMP), "--step-length", "0.1", "--no-step-log", "true", "--no-warnings", "true", "--end", "60",
                   "--tripinfo-output", str(out / "trips.xml"), "--error-log", str(out / "log.txt")])
    try:
        ctl = racer.sumo.Controller(libsumo, {"acc": str(work / "models" / "acc_accel.json")}, share=0.5,
                                    from_type="passenger")
        assert "acc_guard" in libsumo.vehicletype.getIDList() and "acc" in libsumo.vehicletype.getIDList()
        assert libsumo.vehicletype.getTau("acc_guard") == pytest.approx(0.3)
        seen, guarded = set(), 0
        while libsumo.simulation.getTime() < 60 - 1e-9:
            libsumo.simulationStep()
            ctl.step()
            seen.update(ctl.controlled())
            # (a car handed to SUMO is on its own type; every other is on the guard)
            guarded += sum(libsumo.vehicle.getTypeID(v) == "acc_guard" for v in ctl.controlled())
        m = ctl.metrics()
        assert guarded > 0 and m["handovers"] == 0
        assert guarded == m["controlled_steps"]
    finally:
        libsumo.close()
    assert m["controlled_vehicles"] == len(seen) > 0 and m["safety"] == "sumo"
    assert m["responsible_vehicle_steps"] == m["controlled_steps"]


def test_bad_arguments_are_python_errors_naming_what(work, tmp_path):
    _need_sumo()
    model = str(work / "models" / "acc_accel.json")
    with pytest.raises(TypeError, match="control"):
        racer.sumo.Controller(libsumo, {})
    with pytest.raises(ValueError, match="share and from_type go together"):
        racer.sumo.Controller(libsumo, {"acc": model}, share=0.5)
    with pytest.raises(ValueError, match="safety"):
        racer.sumo.Controller(libsumo, {"acc": model}, safety="maybe")
    libsumo.start(["sumo", "-c", str(RAMP), "--step-length", "0.1", "--no-step-log", "true", "--no-warnings", "true",
                   "--tripinfo-output", str(tmp_path / "trips.xml"), "--error-log", str(tmp_path / "log.txt")])
    try:
        with pytest.raises(racer.InputError, match="no vType 'acc'.*passenger") as e:
            racer.sumo.Controller(libsumo, {"acc": model})
        assert e.value.field == "control"
        with pytest.raises(racer.InputError, match="no vType 'lorry'") as e:
            racer.sumo.Controller(libsumo, {"acc": model}, share=0.3, from_type="lorry")
        assert e.value.field == "from_type"
        bad = tmp_path / "bad.json"
        bad.write_text('{"kind": "acc", "params": {}}')
        with pytest.raises(racer.InputError, match="bad.json"):
            racer.sumo.Controller(libsumo, {"passenger": str(bad)})
        for kwargs, error, what in [(dict(set_speed="fast"), ValueError, "set_speed"), (dict(set_speed=None), ValueError, "set_speed"),
                                    (dict(seed=-1), ValueError, "seed"), (dict(seed=1.5), ValueError, "seed"),
                                    (dict(threads=0), ValueError, "threads"), (dict(warn=1), TypeError, "warn"),
                                    (dict(share=0.3, from_type=5), TypeError, "from_type"),
                                    (dict(subscriptions="yes"), TypeError, "subscriptions")]:
            with pytest.raises(error, match=what):
                racer.sumo.Controller(libsumo, {"passenger": model}, **kwargs)
        with pytest.raises(racer.InputError, match="not a valid SUMO vType id") as e:
            racer.sumo.Controller(libsumo, {"a b|c": model}, share=0.3, from_type="passenger")
        assert e.value.field == "control"
        with pytest.raises(racer.InputError, match="model.json|no such|cannot"):
            racer.sumo.Controller(libsumo, {"passenger": str(tmp_path / "missing" / "model.json")})
    finally:
        libsumo.close()
