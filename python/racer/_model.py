"""Models and certificates: the Python face of racer's C++ runtime (docs/python.md).

Everything numeric happens in racer._racer, which links the libraries racer-train and racer-sumo
use; this layer turns Python values into the arrays it reads and says clearly what is wrong with
them. The rules, in one place:

* s, v, vl: 1-D arrays of one length (the batch), or scalars, which broadcast against them.
* history: None, or an array of shape (batch, history_length, 3) of (s, v, vl) rows, oldest first,
  whose last row IS the current state (it must equal (s, v, vl) exactly). None means the steady
  history: every row equal to the current (s, v, vl).
* NaN or inf in s, v, vl or history is a ValueError: the C++ runtime returns NaN for a NaN input and
  may return a finite number for an infinite one (saturated activations), and neither is an answer.
  set_speed may be NaN (the model's own calibrated set speed, the default) or +inf (none binds).
"""

import json
import numbers
import os

import numpy as np

from . import _racer

InputError = _racer.InputError


def _as_1d(name, x):
    if isinstance(x, (bool, np.bool_)) or isinstance(x, (str, bytes)):
        raise TypeError(f"{name} must be a number or a 1-D array of numbers, not {type(x).__name__}")
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise TypeError(f"{name} must be a number or a 1-D array of numbers: {e}") from None
    if a.ndim > 1:
        raise ValueError(f"{name} must be a scalar or a 1-D array, got shape {a.shape} (flatten it with .ravel())")
    return a


def _batch(named):
    """Broadcasts scalars against the 1-D arrays; arrays must agree in length."""
    arrays = {k: _as_1d(k, v) for k, v in named.items()}
    lengths = {k: a.shape[0] for k, a in arrays.items() if a.ndim == 1}
    if len(set(lengths.values())) > 1:
        desc = ", ".join(f"{k} has {n}" for k, n in lengths.items())
        raise ValueError(f"s, v and vl must have the same length: {desc}")
    n = next(iter(lengths.values())) if lengths else 1
    return n, {k: np.broadcast_to(a, (n,)) for k, a in arrays.items()}


def _check_finite(name, a):
    bad = ~np.isfinite(a)
    if bad.any():
        idx = np.argwhere(bad)[0]
        where = idx[0] if idx.size == 1 else tuple(int(i) for i in idx)
        raise ValueError(f"{name} holds a non-finite value ({a[tuple(idx)]}) at index {where}: "
                         "racer's models need finite states")


class Model:
    """A racer model file loaded by the C++ runtime (racer.load)."""

    def __init__(self, path, precision="float"):
        if not isinstance(path, (str, os.PathLike)):
            raise TypeError(f"path must be a file name, not {type(path).__name__}")
        if precision not in ("float", "double"):
            raise ValueError(f"precision must be 'float' or 'double', not {precision!r}")
        self._m = _racer.Model(os.fspath(path), precision)
        self.path = self._m.path
        self.meta = json.loads(self._m.meta_json())
        self.params = json.loads(self._m.params_json())
        blend = self._m.blend_json()
        self.blend = None if blend is None else json.loads(blend)
        # The training support of a blend (the occupied (v, z) cells where its network drives;
        # runtime/support_blend.h), or None.
        self.support = None if self.blend is None else self.blend.get("support")
        env = self._m.envelope_json()
        self.envelope = None if env is None else _box_dict(json.loads(env))

    kind = property(lambda self: self._m.kind, doc="the model file's kind (ovrv, acc, racer, racer-s, ...)")
    history_length = property(lambda self: self._m.history_length,
                              doc="states (the current one included) a call reads; 1 for physical laws")
    recurrent = property(lambda self: self._m.recurrent_size > 0,
                         doc="a streaming kind (racer-s): model.state(batch) carries its LSTM state")
    defined_everywhere = property(lambda self: self._m.defined_everywhere,
                                  doc="a law, or a network blended with its car's law: fed the true state")
    learned = property(lambda self: self._m.learned, doc="a network gives the commands (alone or blended)")
    precision = property(lambda self: self._m.precision,
                         doc="'float' (the fp32 kernels evaluate and SUMO run) or 'double' (the reference)")

    @property
    def runtime_box(self):
        """The box of states the runtime feeds the model (certify's default box)."""
        lo, hi = self._m.runtime_box()
        return {"s": (lo[0], hi[0]), "v": (lo[1], hi[1]), "r": (lo[2], hi[2])}

    def __repr__(self):
        return f"<racer.Model {self.kind} from {self.path!r}, history {self.history_length}, {self.precision}>"

    def state(self, batch):
        """The recurrent state of `batch` vehicles for a streaming kind (racer-s)."""
        if isinstance(batch, (bool, np.bool_)) or not isinstance(batch, numbers.Integral) or batch < 1:
            raise ValueError(f"batch must be a positive integer, not {batch!r}")
        return State(self, int(batch))

    def _inputs(self, s, v, vl, set_speed):
        named = {"s": s, "v": v, "vl": vl}
        if set_speed is not None:
            named["set_speed"] = set_speed
        n, a = _batch(named)
        for k in ("s", "v", "vl"):
            _check_finite(k, a[k])
        sp = a.get("set_speed", np.full(n, np.nan))
        if np.isneginf(sp).any():
            raise ValueError("set_speed must be finite, NaN (the model's own) or +inf (none), not -inf")
        current = np.stack([a["s"], a["v"], a["vl"]], axis=1)
        return n, current, np.ascontiguousarray(sp, dtype=np.float64)

    def _window(self, n, current, history, h):
        if history is None:
            return np.ascontiguousarray(np.repeat(current[:, None, :], h, axis=1))
        try:
            hist = np.asarray(history, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise TypeError(f"history must be an array of numbers: {e}") from None
        if hist.shape != (n, h, 3):
            raise ValueError(f"history must have shape (batch, history_length, 3) = ({n}, {h}, 3) for this "
                             f"{self.kind} model, got {hist.shape}")
        _check_finite("history", hist)
        if not np.array_equal(hist[:, -1, :], current):
            i = int(np.argwhere((hist[:, -1, :] != current).any(axis=1))[0][0])
            raise ValueError(f"history[{i}, -1] (the current row) is {tuple(hist[i, -1])}, but (s, v, vl)[{i}] is "
                             f"{tuple(current[i])}: the last history row must be the current state")
        return np.ascontiguousarray(hist)

    def acceleration(self, s, v, vl, history=None, state=None, set_speed=None, envelope=False):
        """Accelerations (m/s^2, a NumPy array of the batch's length) at the states (s, v, vl).

        history: see the module's rules; state: a racer-s model's State (model.state(batch)),
        advanced one step by the call; its first call starts it from `history` (or the steady one),
        later calls read the current state only, so history must then be None.
        set_speed: the ACC set speed (m/s) of each vehicle, NaN = the model's calibrated one.
        envelope: feed a network through its file's training envelope as racer-sumo and
        `evaluate --envelope model` do (no effect on a model defined everywhere).
        """
        n, current, sp = self._inputs(s, v, vl, set_speed)
        if state is not None:
            if not isinstance(state, State) or state.model is not self:
                raise TypeError("state must come from this model's state(batch)")
            if state.batch != n:
                raise ValueError(f"state carries {state.batch} vehicles, the call has {n}")
            if state.started:
                if history is not None:
                    raise ValueError("this state has already started (it carries its own history); call "
                                     "state.reset() to start it again from a history")
                return state._s.step(np.ascontiguousarray(current[:, None, :]), sp, bool(envelope))
            window = self._window(n, current, history, self.history_length)
            return state._s.step(window, sp, bool(envelope))
        if n == 0:
            return np.empty(0)
        window = self._window(n, current, history, self.history_length)
        return self._m.acceleration(window, sp, bool(envelope))

    def learned_share(self, s, v, vl, set_speed=None, envelope=False):
        """The share of the command the learned part has authority over at each current state:
        1 for a network, 0 for a law, the support gate for a blend (racer-sumo counts >= 0.5 as
        learned)."""
        n, current, sp = self._inputs(s, v, vl, set_speed)
        if n == 0:
            return np.empty(0)
        return self._m.learned_shares(np.ascontiguousarray(current[:, None, :]), sp, bool(envelope))


class State:
    """The LSTM states of a batch of vehicles driven by a streaming model (model.state(batch))."""

    def __init__(self, model, batch):
        self.model = model
        self._s = _racer.StreamState(model._m, batch)

    batch = property(lambda self: self._s.batch)
    started = property(lambda self: self._s.started,
                       doc="False until the first acceleration() call has started it from a history")

    def reset(self):
        """The next acceleration() call starts every state afresh from its history."""
        self._s.reset()

    def __repr__(self):
        return f"<racer.State of {self.batch} vehicles, {'started' if self.started else 'not started'}>"


def load(path, precision="float"):
    """Loads a racer model file (racer-train calibrate --save-dir / train / catalog).

    precision: 'float' (default) runs a network on the fp32 kernels, as racer-train evaluate and
    racer-sumo do; 'double' on the double reference path (they agree within 1e-5 m/s^2). Physical
    laws compute in double either way. A bad or missing file raises racer.InputError (a ValueError)
    naming the file and the field.
    """
    return Model(path, precision)


def _box_dict(j):
    return {k: (float(j[k][0]), float(j[k][1])) for k in ("s", "v", "r")}


def _box_text(box):
    if not isinstance(box, dict):
        raise TypeError(f"box must be a dict like {{'s': (lo, hi), 'v': (lo, hi), 'r': (lo, hi)}}, not "
                        f"{type(box).__name__}")
    parts = []
    for name, rng in box.items():
        if not isinstance(name, str):
            raise TypeError(f"box keys must be 's', 'v' or 'r', not {name!r}")
        try:
            lo, hi = (float(x) for x in rng)
        except (TypeError, ValueError):
            raise TypeError(f"box[{name!r}] must be a pair of numbers (lo, hi), not {rng!r}") from None
        # repr() round-trips a float exactly, so the C++ parser reads the very numbers given.
        parts.append(f"{name}={lo!r}:{hi!r}")
    return ",".join(parts)


def _arrays(ce):
    if ce is not None and "window" in ce:
        ce["window"] = np.asarray(ce["window"], dtype=np.float64).reshape(-1, 3)
    return ce


def certify(model, box=None, budget_s=10, seed=0, history="any", derivative="both", max_boxes=200000,
            samples=4096):
    """Proves or refutes da/dv <= 0, da/ds >= 0, da/dr >= 0 over a box of states, as
    `racer-train certify --json` does; returns that JSON as a dict whose counterexample windows
    are NumPy arrays of (s, v, vl) rows, oldest first.

    box: {'s': (lo, hi), 'v': (lo, hi), 'r': (lo, hi)}, any subset; the coordinates not given keep
    the runtime box (model.runtime_box, the CLI's default). Checked by the CLI's own --box parser.
    """
    if not isinstance(model, Model):
        raise TypeError(f"model must be a racer.Model (racer.load), not {type(model).__name__}")
    text = "" if box is None else _box_text(box)
    if text == "" and box is not None:
        raise ValueError("box is empty: give at least one of 's', 'v', 'r', or None for the runtime box")
    for name, x in (("budget_s", budget_s), ("seed", seed), ("max_boxes", max_boxes), ("samples", samples)):
        if isinstance(x, bool) or not isinstance(x, numbers.Real):
            raise TypeError(f"{name} must be a number, not {type(x).__name__}")
    for name, x in (("seed", seed), ("max_boxes", max_boxes), ("samples", samples)):
        if not isinstance(x, numbers.Integral) or x < 0:
            raise ValueError(f"{name} must be a non-negative integer, not {x!r}")
    try:
        doc = json.loads(_racer.certify_json(model._m, text, float(budget_s), int(max_boxes), int(seed),
                                             int(samples), str(history), str(derivative)))
    except InputError as e:
        if getattr(e, "field", "") != "--box":
            raise
        # The CLI's parser names its option; say which argument it was here.
        why = str(e).split(": ", 1)[-1]
        err = InputError(f"box {box!r}: {why}")
        err.file, err.line, err.field = "", 0, "box"
        raise err from None
    doc["box"] = _box_dict(doc["box"])
    for v in doc["verdicts"]:
        _arrays(v.get("counterexample"))
    if doc.get("fp32_path"):
        _arrays(doc["fp32_path"].get("counterexample"))
    return doc
