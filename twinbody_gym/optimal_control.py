"""The solver's name before 0.7.0, kept for users' imports: everything is in :mod:`twinbody_gym.ocp`.

``from twinbody_gym.optimal_control import LandingOCP`` and
``python -m twinbody_gym.optimal_control --case 1 --plot case1.png`` work as they did.
"""

from twinbody_gym.ocp import *  # noqa: F403  (the same public names)
from twinbody_gym.ocp import __all__  # noqa: F401
from twinbody_gym.ocp.cli import main

if __name__ == "__main__":
    main()
