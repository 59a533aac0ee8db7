from os import PathLike
from typing import Any, Dict, Optional, Union

from . import learn as learn
from ._ilc import (
    __version__ as __version__,
    Law as Law,
    Nominal as Nominal,
    SimulatedPlant as SimulatedPlant,
    StateSpace as StateSpace,
    TrialLoop as TrialLoop,
    kinds as kinds,
    law as law,
    lift as lift,
    simulate_plant as simulate_plant,
)

def run(config: Union[str, PathLike[str]], out: Optional[Union[str, PathLike[str]]] = None) -> Dict[str, Any]:
    """Runs every ``[[run]]`` of a config and returns the summary as a dict (files only with ``out``)."""

def check(
    config: Union[str, PathLike[str]],
    set: Optional[list] = None,
    exact_certificates: bool = False,
    suggest: bool = False,
) -> Dict[str, Any]:
    """The certificates of a config (``ilc check CONFIG --json``) as a dict, without running."""
