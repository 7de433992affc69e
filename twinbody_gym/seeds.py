"""The project's named seed ranges, each drop ``env.reset(seed=...)`` of ``TwinBody-v0`` (or of
``TwinBody-Goal-v0``, whose seed also draws the goal), once.

They are far apart, so that no drop is in two of them: a learned policy is judged on drops it never
trained on and was not selected on.

| range | seeds | used for |
| --- | --- | --- |
| :data:`REPORT_SEED` | 0 and up (200) | the landing report, ``evaluate.py``: judged on, never trained or selected on |
| :data:`VALIDATION_SEED` | 1,000,000 and up (100) | choosing checkpoints and rounds (``train.py``, ``agents.dagger``) |
| :data:`DEMO_SOLVE_SEED` | 2,000,000 and up | drops solved anew for demonstrations (``train.py --demo-solve``) |
| :data:`ROBUSTNESS_SEED` | 3,000,000 and up | the robustness table's drops (``bench/robustness.py``, ``bench/replan_speed.py``) |
| :data:`LIBRARY_SEED_BASE` | 1,000,000,000 and up | the plan libraries' drops (of ``TwinBody-v0`` and of ``TwinBody-Goal-v0``): the training drops of SAC's demonstrations, of DAgger and of the Minari datasets |
"""

REPORT_SEED = 0
VALIDATION_SEED = 1_000_000
DEMO_SOLVE_SEED = 2_000_000
ROBUSTNESS_SEED = 3_000_000
LIBRARY_SEED_BASE = 1_000_000_000
