"""The landing-posture optimal-control problem (paper Sec. III), solved by direct multiple shooting.

The paper minimises (Eq. 31)

    J = x(tf)ᵀ W x(tf) + ∫ (xᵀ J x + τᵀ K τ) dt

subject to the dynamics (Eq. 24-25), the initial state (Eq. 26), the terminal constraints
Ψ = 0 on the L-body posture and all velocities (Eq. 29) and |τ| <= τmax (Eq. 30), and solves it
indirectly (costates, backward sweep, hand-picked multipliers ν: the "fatal defect", Sec. IV). Here
it is transcribed directly and handed to IPOPT through CasADi. The package, one job a module:

| module | what |
| --- | --- |
| :mod:`~twinbody_gym.ocp.problem` | weights (Tables II-III), the terminal set (Eq. 29 or the success criterion), :class:`Solution` and its statuses, the horizon |
| :mod:`~twinbody_gym.ocp.transcription` | the NLP: multiple shooting of the analytic model, cached per horizon, compiled to C on request |
| :mod:`~twinbody_gym.ocp.guesses` | initial guesses: rest, a solved plan, torques rolled out, hinge loops |
| :mod:`~twinbody_gym.ocp.cascade` | the ordered stages a drop is tried with (:data:`STAGES`) |
| :mod:`~twinbody_gym.ocp.solver` | :class:`LandingOCP`, the front door |
| :mod:`~twinbody_gym.ocp.cli` | ``python -m twinbody_gym.ocp --case 1 --plot case1.png`` |

Terminal set (:class:`TerminalSet`). Ψ = 0 asks for one exact posture at rest; it stays for the
paper's Table I (orientation targets). For a face target the default terminal set is what the
success criterion asks, with margins (the face within 5° of down, every rate within 0.5 rad/s,
the R-body 1 mm above the L-body's lowest point in the world frame): a landing needs no more, and
far more drops can reach it (``docs/paper-reading.md`` section 3).
"""

from twinbody_gym.ocp.cascade import CASCADE, DEFAULT_STAGES, STAGES
from twinbody_gym.ocp.cli import plot_solution
from twinbody_gym.ocp.problem import (
    CLEARANCE,
    J_LEVELS,
    K_LEVELS,
    LENGTH_SCALE,
    PSI_TOLERANCE,
    STATUSES,
    DualStart,
    Solution,
    TerminalSet,
    TorqueGuesses,
    Weights,
    fall_horizon,
    horizon_steps,
)
from twinbody_gym.ocp.solver import SHOOTING_DT, LandingOCP, shooting_interval
from twinbody_gym.ocp.transcription import JIT_MIN_SOLVES

__all__ = [
    "CASCADE",
    "CLEARANCE",
    "DEFAULT_STAGES",
    "JIT_MIN_SOLVES",
    "J_LEVELS",
    "K_LEVELS",
    "LENGTH_SCALE",
    "PSI_TOLERANCE",
    "SHOOTING_DT",
    "STAGES",
    "STATUSES",
    "DualStart",
    "LandingOCP",
    "Solution",
    "TerminalSet",
    "TorqueGuesses",
    "Weights",
    "fall_horizon",
    "horizon_steps",
    "plot_solution",
    "shooting_interval",
]
