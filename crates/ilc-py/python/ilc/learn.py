"""``ilc learn`` from Python: a folder that learns from trials run on a real machine.

``init`` designs the run's law on the config's nominal model and writes the first input
(``DIR/u_000.csv`` and ``.npy``); run it on the machine and save the measured output as
``DIR/y_000.csv`` (or ``.npy``); ``step`` reads every measured output and writes the next input
(or a law's extra experiment, ``probe_k``); ``status`` reads the folder and writes nothing. Each
returns the folder's ``summary.json`` as a dict: ``status`` (``awaiting_output``,
``awaiting_probe``, or how the run ended), ``next`` (the file expected next),
``last_input``, ``best_input`` and the run's ``result``. The same folder works with the CLI
(``ilc learn step DIR``) and back. The machine guard of the config (``[plant.actual]
input_limit``) applies: no input file ever exceeds it.

>>> import ilc
>>> s = ilc.learn.init("configs/seed.toml", "ilc-qp", "lab/qp")   # doctest: +SKIP
>>> s["next"]["output"]                                             # doctest: +SKIP
'y_000.csv'
"""
import json as _json
import os as _os

from ._ilc import learn_json as _learn_json

__all__ = ["init", "step", "status"]


def init(config, run, dir, plots=False):
    """Creates the folder ``dir`` (it must not exist or be empty) for the ``[[run]]`` named
    ``run`` of ``config``; returns its summary. ``ValueError`` for an invalid config or run."""
    return _json.loads(_learn_json("init", _os.fspath(dir), _os.fspath(config), str(run),
                                   False, bool(plots)))


def step(dir, verify=False, plots=False):
    """Reads the measured outputs in ``dir`` and writes the next input; returns the summary.
    ``verify=True`` replays every recorded trial from u_0 and checks the stored loop."""
    return _json.loads(_learn_json("step", _os.fspath(dir), None, None, bool(verify),
                                   bool(plots)))


def status(dir):
    """The folder's summary, writing nothing."""
    return _json.loads(_learn_json("status", _os.fspath(dir), None, None, False, False))
