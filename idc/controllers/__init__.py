"""Scripted robots for comparison, reading the simulator's true state: goal-PD and the trivial controllers
(:mod:`.goal_pd`), the social-force robot (:mod:`.sf_robot`), ORCA (:mod:`.orca`) and the space-time oracle
(:mod:`.oracle`). They import :mod:`idc.sim` and :mod:`idc.envs` only; nothing below the stages and eval
imports them.
"""

import idc.sim  # noqa: F401  (sets the numba cache directory before any kernel here is compiled)
