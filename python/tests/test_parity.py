"""Same numbers as the C++ tools: racer-train evaluate's closed loop, replayed step by step.

evaluate --trace writes every step's simulated state and the acceleration the model gave there
(eval/closed_loop.cpp: the window of the model's own simulated states, the true leader speed; a
streaming model's state started from the warm-up window, then advanced one state per step). The
same windows through racer.Model.acceleration must give the same accelerations. The trace prints 10
significant digits, so the inputs Python reads are the C++ ones to ~1e-9 relative; 1e-6 m/s^2 is
far above what that moves and far below any difference in the computation.
"""

import numpy as np
import pytest

import racer
from conftest import run

TOL = 1e-6


def trace_of(work, model, *extra):
    path = work / f"trace_{model}{'_'.join(extra)}.csv"
    if not path.exists():
        data = work / "data" / "synth_max_gap.csv"
        run("racer-train", "evaluate", data, "--model", work / "models" / f"{model}.json", "--trace", path, *extra)
    t = np.genfromtxt(path, delimiter=",", names=True)
    steps = np.flatnonzero(np.isfinite(t["accel_mps2"]))
    assert steps.size > 100
    return t, steps


def windows(t, steps, h):
    rows = np.stack([t["spacing_m"], t["speed_mps"], t["lead_speed_mps"]], axis=1)
    return np.stack([rows[j - h + 1: j + 1] for j in steps])


def replay(m, t, steps, envelope=False):
    """The closed loop again, driven from Python: the model reads its own simulated states (the
    trace's warm-up rows, then what this loop integrates) with eval/integrator.h's paper Euler step,
    v' = max(0, v + a dt), s' = s + (vl - v) dt. Returns the simulated spacing and speed."""
    s, v, vl = t["spacing_m"].copy(), t["speed_mps"].copy(), t["lead_speed_mps"]
    dt = t["time_s"][1] - t["time_s"][0]
    h = m.history_length
    st = m.state(1) if m.recurrent else None
    for j in steps:
        hist = np.stack([s[j - h + 1: j + 1], v[j - h + 1: j + 1], vl[j - h + 1: j + 1]], axis=1)[None]
        if st is not None and st.started:
            hist = None
        a = m.acceleration(s[j], v[j], vl[j], history=hist, state=st, envelope=envelope)[0]
        s[j + 1] = s[j] + (vl[j] - v[j]) * dt
        v[j + 1] = max(0.0, v[j] + a * dt)
    return s, v


@pytest.mark.parametrize("model", ["ovrv_accel", "acc_accel", "racer", "racer-s", "nn"])
def test_closed_loop_trajectories_match_evaluate(work, model):
    # The whole trajectory, not only each step's answer: Python drives the same closed loop and
    # lands on evaluate's simulated spacing and speed to 1e-6 m and m/s at every step.
    m = racer.load(work / "models" / f"{model}.json")
    extra = ("--envelope", "model") if model == "nn" else ()
    t, steps = trace_of(work, model, *extra)
    s, v = replay(m, t, steps, envelope=bool(extra))
    sim = slice(steps[0] + 1, steps[-1] + 2)
    np.testing.assert_allclose(s[sim], t["spacing_m"][sim], rtol=0, atol=TOL)
    np.testing.assert_allclose(v[sim], t["speed_mps"][sim], rtol=0, atol=TOL)


@pytest.mark.parametrize("model", ["ovrv_accel", "acc_accel", "racer"])
def test_window_models_match_evaluate(work, model):
    m = racer.load(work / "models" / f"{model}.json")
    t, steps = trace_of(work, model)
    w = windows(t, steps, m.history_length)
    a = m.acceleration(w[:, -1, 0], w[:, -1, 1], w[:, -1, 2], history=w)  # one batch of every step
    np.testing.assert_allclose(a, t["accel_mps2"][steps], rtol=0, atol=TOL)


def test_envelope_feeding_matches_evaluate(work):
    # A network without a blend, fed through its file's training envelope as racer-sumo feeds it.
    m = racer.load(work / "models" / "nn.json")
    assert not m.defined_everywhere and m.envelope is not None and m.blend is None and m.support is None
    t, steps = trace_of(work, "nn", "--envelope", "model")
    w = windows(t, steps, m.history_length)
    a = m.acceleration(w[:, -1, 0], w[:, -1, 1], w[:, -1, 2], history=w, envelope=True)
    np.testing.assert_allclose(a, t["accel_mps2"][steps], rtol=0, atol=TOL)
    raw = m.acceleration(w[:, -1, 0], w[:, -1, 1], w[:, -1, 2], history=w)
    assert raw.shape == a.shape


def test_streaming_model_matches_evaluate(work):
    m = racer.load(work / "models" / "racer-s.json")
    assert m.kind == "racer-s" and m.recurrent
    t, steps = trace_of(work, "racer-s")
    assert np.all(np.diff(steps) == 1)
    w = windows(t, steps, m.history_length)
    st = m.state(1)
    a = np.empty(len(steps))
    # The first step starts the state from its warm-up window; every later step reads the current
    # state only and advances the LSTM state past it, as the evaluator and the SUMO controller do.
    a[0] = m.acceleration(w[0, -1, 0], w[0, -1, 1], w[0, -1, 2], history=w[:1], state=st)[0]
    for i in range(1, len(steps)):
        a[i] = m.acceleration(w[i, -1, 0], w[i, -1, 1], w[i, -1, 2], state=st)[0]
    np.testing.assert_allclose(a, t["accel_mps2"][steps], rtol=0, atol=TOL)
    # Without a state a streaming model reads each window afresh (its warm-up): the first step only.
    fresh = m.acceleration(w[:, -1, 0], w[:, -1, 1], w[:, -1, 2], history=w)
    assert abs(fresh[0] - a[0]) <= TOL


def test_streaming_batch_is_per_vehicle(work):
    # A batch of vehicles advances each one's state independently: two copies of one run, one shifted.
    m = racer.load(work / "models" / "racer-s.json")
    t, steps = trace_of(work, "racer-s")
    w = windows(t, steps, m.history_length)
    st1, st2 = m.state(1), m.state(2)
    for i in range(20):
        pair = w[[i, i + 5]] if i == 0 else w[[i, i + 5], -1:]
        one = m.acceleration(w[i, -1, 0], w[i, -1, 1], w[i, -1, 2], history=w[i:i + 1] if i == 0 else None, state=st1)
        two = m.acceleration(pair[:, -1, 0], pair[:, -1, 1], pair[:, -1, 2],
                             history=w[[i, i + 5]] if i == 0 else None, state=st2)
        assert one[0] == two[0]


def test_double_precision_is_the_reference(work):
    f = racer.load(work / "models" / "racer.json")
    d = racer.load(work / "models" / "racer.json", precision="double")
    assert (f.precision, d.precision) == ("float", "double")
    t, steps = trace_of(work, "racer")
    w = windows(t, steps, f.history_length)
    args = (w[:, -1, 0], w[:, -1, 1], w[:, -1, 2])
    # fp32 kernels against the double path: within 1e-5 m/s^2 (net_model.h), not the same numbers.
    np.testing.assert_allclose(d.acceleration(*args, history=w), f.acceleration(*args, history=w), rtol=0, atol=1e-5)
    law = racer.load(work / "models" / "ovrv_accel.json", precision="float")
    assert law.precision == "double"


def test_steady_history_is_the_current_state_repeated(work):
    m = racer.load(work / "models" / "racer.json")
    assert m.defined_everywhere and m.blend["envelope"]["from_model"] and m.support["cells"]
    # A blend: far outside its training support (a cut-in at speed) its ACC law alone drives.
    assert m.learned_share(8.0, 30.0, 10.0)[0] == 0.0
    s, v, vl = np.array([10.0, 25.0, 40.0]), np.array([5.0, 12.0, 20.0]), np.array([6.0, 12.0, 18.0])
    steady = np.repeat(np.stack([s, v, vl], axis=1)[:, None, :], m.history_length, axis=1)
    np.testing.assert_array_equal(m.acceleration(s, v, vl), m.acceleration(s, v, vl, history=steady))
    # Scalars broadcast against arrays.
    np.testing.assert_array_equal(m.acceleration(s, 12.0, 12.0), m.acceleration(s, np.full(3, 12.0), np.full(3, 12.0)))
    assert m.acceleration(20.0, 10.0, 10.0).shape == (1,)
