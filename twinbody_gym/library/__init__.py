"""The plan library: solved drops, the solver's cache and its warm starts (:mod:`~.plans`), their
file (:mod:`~.format`) and the resumable build (:mod:`~.build`, ``python -m twinbody_gym.library``)."""

from twinbody_gym.library.format import FORMAT_VERSION, LibraryError, PlanRecord, gravity_in_L
from twinbody_gym.library.plans import (
    DEFAULT_LIBRARIES,
    DEFAULT_LIBRARY,
    HEIGHT_WEIGHT,
    SOLVED,
    Neighbour,
    PlanLibrary,
    shipped_library,
)
from twinbody_gym.ocp import STATUSES
from twinbody_gym.seeds import LIBRARY_SEED_BASE

__all__ = [
    "DEFAULT_LIBRARIES",
    "DEFAULT_LIBRARY",
    "FORMAT_VERSION",
    "HEIGHT_WEIGHT",
    "LIBRARY_SEED_BASE",
    "SOLVED",
    "STATUSES",
    "LibraryError",
    "Neighbour",
    "PlanLibrary",
    "PlanRecord",
    "gravity_in_L",
    "shipped_library",
]
