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
    lift,
    simulate_plant,
)
from . import learn
from ._ilc import check_json as _check_json
from ._ilc import law as _law
from ._ilc import run_json as _run_json

__all__ = [
    "__version__",
    "Law",
    "Nominal",
    "SimulatedPlant",
    "StateSpace",
    "TrialLoop",
    "check",
    "kinds",
    "law",
    "learn",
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


def check(config, set=None, exact_certificates=False, suggest=False):
    """The certificates of a config without running it, as ``ilc check CONFIG --json`` prints
    them: a dict with ``valid``, ``steps``, ``dt``, ``uncertainty`` and per run (``runs``) its
    certificate (an interval for the 2-norm of the run's iteration operator; only the upper
    end is proved, with the method that proved it), its robust verdict over the config's
    ``[uncertainty]`` set and, with ``suggest=True``, the fastest robust parameter.

    ``set`` is a list of ``"KEY=VALUE"`` overrides as ``--set`` takes them. Raises
    ``ValueError`` with ``ilc check``'s message for an invalid config.
    """
    text = _check_json(_os.fspath(config), None if set is None else list(set),
                       bool(exact_certificates), bool(suggest))
    return _json.loads(text)


def law(kind, nominal, **keys):
    return _law(kind, nominal, **keys)


def _law_doc():
    lines = [
        "Designs the learning law of ``kind`` on ``nominal`` (an ``ilc.Nominal``), as ``ilc run``",
        "designs it from a TOML ``[[run]]`` table of that kind: the keyword arguments are its keys.",
        "A refused key raises ``ValueError('law \"KIND\": KEY: MESSAGE')``; the defaults and",
        "ranges are in crates/ilc-run/src/methods/<kind>.rs.",
        "",
        "Kinds and their keys (from the runner's registry, ``ilc.kinds()``):",
        "",
    ]
    try:
        for kind, keys in sorted(kinds().items()):
            lines.append(f"- ``{kind}``: " + (", ".join(f"``{k}``" for k in keys) or "no keys"))
    except Exception:  # pragma: no cover - the registry is built in; never expected
        pass
    return "\n".join(lines)


law.__doc__ = _law_doc()
