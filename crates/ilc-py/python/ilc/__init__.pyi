from os import PathLike
from typing import Any, Dict, Optional, Union

from ._ilc import (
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
