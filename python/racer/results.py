"""racer-sumo's outputs as data frames (docs/python.md). Pure Python: the files are racer's own
CSV and JSON (sumo_cf/measure/emissions.h, trace.h; sumo_cf/study/sweep_store.h), so reading them
needs no C++. pandas objects when pandas imports, else plain dicts and lists of row dicts."""

import csv
import io
import json
import math
import os

try:
    import pandas as _pd
except ImportError:  # pandas is optional: plain Python structures then
    _pd = None

from ._model import InputError


def _error(path, line, field, message):
    # The C++ InputError's message format (trainer/common/error.cpp), with the same attributes.
    text = str(path)
    if line:
        text += f":{line}"
    if field:
        text += (": field '" if text.endswith(".json") else ": column '") + field + "'"
    e = InputError(f"{text}: {message}")
    e.file, e.line, e.field = str(path), line, field
    return e


def _number(text):
    if text == "":
        return math.nan
    try:
        return float(text)
    except ValueError:
        return text


def _table(path, text):
    """A CSV (first line the header) as a DataFrame, or a list of row dicts with numbers parsed."""
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or not rows[0]:
        raise _error(path, 1, "", "empty: expected a header line")
    header = rows[0]
    for i, r in enumerate(rows[1:], start=2):
        if len(r) != len(header):
            raise _error(path, i, "", f"{len(r)} fields, the header has {len(header)}")
    if _pd is not None:
        return _pd.read_csv(io.StringIO(text))
    return [{k: _number(x) for k, x in zip(header, r)} for r in rows[1:]]


def _read(path):
    try:
        with open(path, encoding="utf-8") as f:
            return f.read()
    except FileNotFoundError:
        raise _error(path, 0, "", "no such file") from None
    except OSError as e:
        raise _error(path, 0, "", f"cannot be read: {e.strerror}") from None


def _flat(d, prefix=""):
    out = {}
    for k, x in d.items():
        key = prefix + k
        if isinstance(x, dict):
            out.update(_flat(x, key + "."))
        elif not isinstance(x, list):
            out[key] = math.nan if x is None else x
    return out


def read_metrics(run_dir):
    """A racer-sumo platoon/ring/bottleneck/onramp/run output folder.

    Returns a dict:
      metrics     metrics.json as written (nested dicts and lists),
      summary     its scalar fields flattened with dotted names ("detector.flow_veh_per_h"),
                  a pandas Series (a dict without pandas): rows to concatenate across runs,
      vehicles    vehicles.csv, one row per vehicle (trip, fuel, CO2),
      trajectory  trajectory.csv, one row per vehicle and step, or None where it was not written
                  (--no-trajectory; `run` writes it only with --trajectory).
    Empty CSV fields (values SUMO did not have) are NaN.
    """
    run_dir = os.fspath(run_dir)
    if not os.path.isdir(run_dir):
        raise _error(run_dir, 0, "", "not a folder (expected a racer-sumo output folder with metrics.json)")
    mpath = os.path.join(run_dir, "metrics.json")
    try:
        metrics = json.loads(_read(mpath))
    except json.JSONDecodeError as e:
        raise _error(mpath, e.lineno, "", f"not valid JSON: {e.msg}") from None
    if not isinstance(metrics, dict):
        raise _error(mpath, 0, "", "expected a JSON object")
    vpath = os.path.join(run_dir, "vehicles.csv")
    out = {"metrics": metrics, "summary": _flat(metrics), "vehicles": _table(vpath, _read(vpath)), "trajectory": None}
    if _pd is not None:
        out["summary"] = _pd.Series(out["summary"], dtype=object)
    tpath = os.path.join(run_dir, "trajectory.csv")
    if os.path.exists(tpath):
        out["trajectory"] = _table(tpath, _read(tpath))
    return out


def read_runs(sweep_dir):
    """A racer-sumo sweep folder's runs.csv (or the file itself): one row per finished run, columns
    config, scenario, model, penetration, seed and the run metrics (sumo_cf/measure/run_metrics.cpp).

    As racer-sumo reads it: a last line without its newline (a run killed while writing) is left
    out. Rows of earlier configurations of the same folder stay, told apart by the config column
    (the sweep's fingerprint of its settings); the report uses the current configuration's only.
    """
    path = os.fspath(sweep_dir)
    if os.path.isdir(path):
        path = os.path.join(path, "runs.csv")
    text = _read(path)
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    header = text.split("\n", 1)[0].split(",")
    if header[:5] != ["config", "scenario", "model", "penetration", "seed"]:
        raise _error(path, 1, "", "not a racer-sumo sweep results file (expected the header "
                                  "config,scenario,model,penetration,seed,...)")
    return _table(path, text)
