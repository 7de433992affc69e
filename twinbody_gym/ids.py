"""The registered environment ids, once (registration is in :mod:`twinbody_gym`)."""

#: Random drops (0.5-1.8 m, any orientation), target: battery face down.
ENV_ID = "TwinBody-v0"
#: The paper's Table I cases, by case number.
CASE_ENV_IDS = {1: "TwinBody-Case1-v0", 2: "TwinBody-Case2-v0"}
#: Random drops as they happen: spin at release, sensor noise, motor lag, model errors.
ROBUST_ENV_ID = "TwinBody-Robust-v0"
#: The ids whose observation is a flat vector (Obs).
ENV_IDS = (ENV_ID, *CASE_ENV_IDS.values(), ROBUST_ENV_ID)
#: Random drops, a desired posture drawn per episode; Dict observations (the goal convention).
GOAL_ENV_ID = "TwinBody-Goal-v0"
#: Envs whose seeds give another env's drops (perturbed after the drop is drawn): that env's plan
#: library and demonstrations serve them.
SAME_DROPS_AS = {ROBUST_ENV_ID: ENV_ID}
