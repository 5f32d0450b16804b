"""racer from Python: load racer's model files and run them on the C++ runtime racer-train and
racer-sumo use, certify them, and read racer-sumo's results as data frames (docs/python.md).

    import racer
    m = racer.load("out/demo/models/racer.json")
    a = m.acceleration(s=[20.0, 30.0], v=[15.0, 15.0], vl=[15.0, 16.0])
    cert = racer.certify(m, budget_s=5)
"""

from ._model import InputError, Model, State, certify, load
from .results import read_metrics, read_runs
from . import sumo  # racer.sumo.Controller: racer-sumo run's driver in your own TraCI loop

__all__ = ["InputError", "Model", "State", "certify", "load", "read_metrics", "read_runs", "sumo"]
