"""racer's cars in your own TraCI loop (docs/python.md, "Driving SUMO from your own script").

    import libsumo as traci          # or: import traci (the socket client)
    import racer.sumo
    traci.start(["sumo", "-c", "my.sumocfg", "--step-length", "0.1"])
    ctl = racer.sumo.Controller(traci, control={"acc": "m.json"}, safety="sumo")
    while traci.simulation.getMinExpectedNumber() > 0:
        traci.simulationStep()
        ctl.step()
    print(ctl.metrics()["own_command_share"])
    traci.close()

The controller is racer-sumo run's, in C++ (python/src/sumo_controller.cpp): every vehicle that
departs with a controlled vType (or, with share and from_type, the share of from_type's vehicles
switched to a new type) is driven by its model from the step it departs to the step it arrives,
through the same leaders, envelope or support policy, set-speed rule, safety layer and accounting,
so its trajectories are racer-sumo run's (to 1e-6 m, python/tests/test_sumo_controller.py). Only
the calls into SUMO go through your module.
"""

import csv
import io
import json
import math
import numbers
import os

from . import _racer
from ._model import InputError

try:
    import pandas as _pd
except ImportError:  # pandas is optional
    _pd = None


class Controller:
    """Drives the vehicles of the given vTypes with racer's models in a TraCI loop the caller steps.

    traci: SUMO's Python ``traci`` or ``libsumo`` module (or anything with their API), already
        started; SUMO's step should be the models' data step (0.1 s for racer's data), which racer
        warns about otherwise.
    control: {vType id: model file}. A vType the simulation defines is driven whenever one of its
        vehicles departs; with ``share`` and ``from_type``, exactly one entry names a new type, a
        copy of from_type that a share of from_type's departing vehicles is switched to (the
        penetration draw of racer-sumo run: the same vehicles for the same seed).
    safety: "sumo" (default): SUMO's safe speed bounds every command, a car outside its model's
        envelope is handed to SUMO's model of its vType (racer-sumo run --safety sumo). Each
        controlled type needs its guard vType, TYPE_guard: the one the scenario defines (racer-sumo
        run's derived scenario has them) or, if there is none, a copy of TYPE made now with the
        guard's parameters (tau 0.3 s, decel = emergencyDecel 9 m/s^2, accel 10, sigma 0, an action
        every step). SUMO keeps the copied type's car-following model, so the guard is racer-sumo
        run's exactly when that is Krauss, SUMO's default. "off": racer's command as given, but for
        the traffic rules.
    set_speed: "road" (default): every ACC law's set speed is the car's desired speed on its lane;
        "model": the calibrated one (a test-track replay).
    record_trajectories: keep per-step traces of the controlled vehicles (``trajectories()``).
    subscriptions: read every vehicle's speed, leader, lane, allowed speed and next light through
        TraCI subscriptions, one getAllSubscriptionResults per step (the default over the socket,
        where each read is a round trip), or by one call per read (the default with libsumo: in
        process a read is a direct call, while SUMO computes every subscribed value each step and
        libsumo's simulationStep converts them all into Python; bench/bench_python_controller.py).
    warn: a function called with each warning (default: printed to stderr).

    Call ``step()`` once after every ``traci.simulationStep()`` (a second call for the same step, or
    a step left out, is a racer.InputError: it would drive or count a step twice, or not at all).
    A vehicle the script removes (traci.vehicle.remove) leaves its controller as an arrival does.
    With subscriptions, do not subscribe the leader (subscribeLeader, VAR_LEADER) of a controlled
    car yourself: SUMO keeps one look-ahead per vehicle, and the controller would read yours.
    """

    def __init__(self, traci, control, safety="sumo", share=None, from_type=None, seed=0, set_speed="road",
                 record_trajectories=False, threads=1, subscriptions=None, warn=None):
        if not hasattr(_racer, "SumoController"):
            raise ImportError("racer was built without SUMO (-DRACER_WITH_SUMO=OFF): racer.sumo.Controller needs "
                              "racer-sumo's driver; build with Debian's sumo package installed")
        if not isinstance(control, dict) or not control:
            raise TypeError("control must be a non-empty dict {vType id: model file}")
        pairs = []
        for t, f in control.items():
            if not isinstance(t, str):
                raise TypeError(f"control's keys are vType ids (str), not {type(t).__name__}")
            if not isinstance(f, (str, os.PathLike)):
                raise TypeError(f"control[{t!r}] must be a model file path, not {type(f).__name__}")
            pairs.append((t, os.fspath(f)))
        if (share is None) != (from_type is None):
            raise ValueError("share and from_type go together: the share of from_type's vehicles a new type drives")
        if share is not None:
            if isinstance(share, bool) or not isinstance(share, numbers.Real):
                raise TypeError(f"share must be a number in [0, 1], not {type(share).__name__}")
            share = float(share)
            if not 0.0 <= share <= 1.0 or math.isnan(share):
                raise ValueError(f"share must be in [0, 1], not {share}")
            if not isinstance(from_type, str):
                raise TypeError(f"from_type must be a vType id (str), not {type(from_type).__name__}")
        if safety not in ("sumo", "off"):
            raise ValueError(f"safety must be 'sumo' or 'off', not {safety!r}")
        if set_speed not in ("road", "model"):
            raise ValueError(f"set_speed must be 'road' or 'model', not {set_speed!r}")
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or not 0 <= seed < 2**64:
            raise ValueError(f"seed must be an integer in [0, 2**64), not {seed!r}")
        if isinstance(threads, bool) or not isinstance(threads, numbers.Integral) or not 1 <= threads <= 256:
            raise ValueError(f"threads must be an integer in 1..256, not {threads!r}")
        if subscriptions is not None and not isinstance(subscriptions, bool):
            raise TypeError(f"subscriptions must be True, False or None (the backend's default), not {subscriptions!r}")
        if warn is not None and not callable(warn):
            raise TypeError(f"warn must be a function of one str, or None, not {type(warn).__name__}")
        if subscriptions is None:
            is_libsumo = getattr(traci, "isLibsumo", None)
            subscriptions = not (is_libsumo() if callable(is_libsumo) else getattr(traci, "__name__", "") == "libsumo")
        self._traci = traci
        self._c = _racer.SumoController(traci, pairs, safety, -1.0 if share is None else share,
                                        from_type or "", int(seed), set_speed, bool(record_trajectories),
                                        int(threads), subscriptions, warn)

    def step(self):
        """Drives the controlled vehicles for the coming step (call after traci.simulationStep())."""
        self._c.step()

    def metrics(self):
        """What racer-sumo run's metrics.json says of the driving, as a dict: controlled_vehicles,
        controlled_steps, min_gap_m, min_ttc_s, hard_brakes, free_road_share, own_command_share,
        drivers (learned, own_physics, free_road, safe_speed_bounded, handed_to_sumo and their
        shares, interventions_by_cause), interventions, handovers, signal_stops,
        red_light_violations, collisions (from SUMO's getCollisions: what counts as one is your
        SUMO's --collision.* options; run sets action warn and mingap-factor 0), departed, arrived,
        fleet (per model), penetration, and warnings (e.g. a controlled vType no vehicle departed
        with). Fuel and traffic come from SUMO's outputs, which are your script's."""
        return json.loads(self._c.metrics_json())

    def controlled(self):
        """Ids of the vehicles racer drives now, sorted."""
        return self._c.controlled_ids()

    def trajectories(self):
        """The controlled vehicles' traces (record_trajectories=True): a pandas DataFrame, or a list of
        row dicts without pandas, with racer-sumo run's trajectory.csv columns (time_s, vehicle, role,
        position_m, speed_mps, accel_mps2, gap_m, leader_speed_mps, mode)."""
        text = self._c.trajectories_csv()
        if _pd is not None:
            return _pd.read_csv(io.StringIO(text))
        rows = []
        for r in csv.DictReader(io.StringIO(text)):
            rows.append({k: (v if k in ("vehicle", "role") else (math.nan if v == "" else float(v))) for k, v in r.items()})
        return rows


__all__ = ["Controller", "InputError"]
