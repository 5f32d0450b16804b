"""Bad input is a Python exception naming what is wrong (racer.InputError is a ValueError), never a
crash."""

import json

import numpy as np
import pytest

import racer


def test_missing_and_corrupt_model_files(tmp_path):
    with pytest.raises(racer.InputError) as e:
        racer.load(tmp_path / "nope.json")
    assert "nope.json" in str(e.value) and e.value.file.endswith("nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "racer-model", "version": 1, "kind": "ovrv", "params": {"k1": "x"}}')
    with pytest.raises(ValueError) as e:
        racer.load(bad)
    assert "bad.json" in str(e.value) and "params.k1" in str(e.value) and e.value.field == "params.k1"
    bad.write_text('{"format": "racer-model", "version": 1, "kind": "warp", "params": {}}')
    with pytest.raises(racer.InputError, match="unknown model kind 'warp'"):
        racer.load(bad)
    bad.write_text('{"format": "racer-model", "vers')
    with pytest.raises(racer.InputError, match="not valid JSON"):
        racer.load(bad)
    with pytest.raises(TypeError):
        racer.load(3)
    with pytest.raises(ValueError, match="precision"):
        racer.load(bad, precision="half")


def test_truncated_network_weights(work, tmp_path):
    doc = json.loads((work / "models" / "racer.json").read_text())
    doc["params"]["weights"]["out_W"]["data"] = doc["params"]["weights"]["out_W"]["data"][:-1]
    p = tmp_path / "cut.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(racer.InputError, match="out_W") as e:
        racer.load(p)
    assert "cut.json" in str(e.value)


def test_bad_arrays(work):
    m = racer.load(work / "models" / "racer.json")
    h = m.history_length
    with pytest.raises(ValueError, match="same length"):
        m.acceleration([10.0, 20.0], [5.0, 5.0, 5.0], 5.0)
    with pytest.raises(ValueError, match="1-D"):
        m.acceleration(np.ones((2, 2)), 5.0, 5.0)
    with pytest.raises(TypeError):
        m.acceleration("far", 5.0, 5.0)
    with pytest.raises(ValueError, match=r"shape \(batch, history_length, 3\) = \(2, %d, 3\)" % h):
        m.acceleration([10.0, 20.0], 5.0, 5.0, history=np.ones((2, h + 1, 3)))
    with pytest.raises(ValueError, match="current state"):
        m.acceleration([10.0], 5.0, 5.0, history=np.full((1, h, 3), 7.0))
    with pytest.raises(ValueError, match=r"s holds a non-finite value \(nan\) at index 1"):
        m.acceleration([10.0, np.nan], 5.0, 5.0)
    with pytest.raises(ValueError, match="vl holds a non-finite value"):
        m.acceleration(10.0, 5.0, np.inf)
    hist = np.full((1, h, 3), 5.0)
    hist[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match=r"history holds a non-finite value \(nan\) at index \(0, 0, 0\)"):
        m.acceleration(5.0, 5.0, 5.0, history=hist)
    with pytest.raises(ValueError, match="-inf"):
        m.acceleration(10.0, 5.0, 5.0, set_speed=-np.inf)
    assert m.acceleration([], [], []).shape == (0,)


def test_streaming_state_misuse(work):
    m = racer.load(work / "models" / "racer-s.json")
    st = m.state(2)
    with pytest.raises(ValueError, match="2 vehicles"):
        m.acceleration(10.0, 5.0, 5.0, state=st)
    m.acceleration([10.0, 12.0], 5.0, 5.0, state=st)
    assert st.started
    with pytest.raises(ValueError, match="reset"):
        m.acceleration([10.0, 12.0], 5.0, 5.0, history=np.full((2, m.history_length, 3), 5.0), state=st)
    st.reset()
    assert not st.started
    with pytest.raises(TypeError, match="this model"):
        racer.load(work / "models" / "racer-s.json").acceleration([10.0, 12.0], 5.0, 5.0, state=st)
    with pytest.raises(ValueError, match="no recurrent state"):
        racer.load(work / "models" / "racer.json").state(1)
    with pytest.raises(ValueError, match="positive integer"):
        m.state(0)


def test_bad_boxes(work):
    m = racer.load(work / "models" / "ovrv_accel.json")
    with pytest.raises(ValueError, match="box"):
        racer.certify(m, box={"s": (50, 10)})
    with pytest.raises(ValueError, match="box"):
        racer.certify(m, box={"x": (0, 1)})
    with pytest.raises(ValueError, match="box"):
        racer.certify(m, box={"s": (0, float("nan"))})
    with pytest.raises(TypeError, match="pair of numbers"):
        racer.certify(m, box={"s": 5})
    with pytest.raises(TypeError, match="dict"):
        racer.certify(m, box=[(0, 1)])
    with pytest.raises(ValueError, match="empty"):
        racer.certify(m, box={})
    with pytest.raises(ValueError, match="budget"):
        racer.certify(m, budget_s=0)
    with pytest.raises(ValueError, match="history"):
        racer.certify(m, history="some")
    with pytest.raises(TypeError):
        racer.certify("m.json")
