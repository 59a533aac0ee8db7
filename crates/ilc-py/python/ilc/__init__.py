"""Iterative learning control from Python.

The native module ``ilc._ilc`` (Rust, PyO3) does the work; this layer re-exports it and
parses ``run``'s summary into a dict. Every error is a ``ValueError`` with the Rust message.

``law(kind, nominal, **keys)`` designs a learning law through the runner's own registry: the
keyword arguments are the keys of a TOML ``[[run]]`` table of that kind (see
crates/ilc-run/README.md and the module docs of crates/ilc-run/src/methods/<kind>.rs), the law
is the one ``ilc run`` runs from them, and a refused key raises ``ValueError('law "KIND": KEY:
MESSAGE')`` with the config error's words. The kinds: ``qp``, ``norm_optimal``, ``lqr``,
``gradient``, ``filter``, ``constrained`` and ``newton`` (nonlinear models only, so refused on
a linear ``Nominal``); ``kinds()`` returns each kind's keys, from the registry.

>>> import ilc
>>> ilc.run("configs/seed.toml")["runs"][1]["iterations"]   # doctest: +SKIP
4
>>> ilc.kinds()["qp"]                                        # doctest: +SKIP
['solver', 'gain']
"""
import json as _json
import os as _os

from ._ilc import (
    __version__,
    Law,
    Nominal,
    SimulatedPlant,
    StateSpace,
    TrialLoop,
    kinds,
    law,
    lift,
    simulate_plant,
)
from ._ilc import run_json as _run_json

__all__ = [
    "__version__",
    "Law",
    "Nominal",
    "SimulatedPlant",
    "StateSpace",
    "TrialLoop",
    "kinds",
    "law",
    "lift",
    "run",
    "simulate_plant",
]


def run(config, out=None):
    """Runs every ``[[run]]`` of a config and returns the summary (``summary.json``) as a dict.

    Without ``out`` nothing is written; with ``out`` the results folder of ``ilc run CONFIG
    --out OUT`` is written too (it must not exist or be empty). Relative paths are relative to
    the current directory. Raises ``ValueError`` with the message of ``ilc run`` for an invalid
    config (file, line, key and what was expected).
    """
    text = _run_json(_os.fspath(config), None if out is None else _os.fspath(out))
    return _json.loads(text)
