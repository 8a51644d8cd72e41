"""The task layer over the physics of :mod:`idc.sim`: the batched simulator (:mod:`.nav_core`), start and goal
sampling and termination (:mod:`.task`), the reward terms (:mod:`.rewards`), the state layouts
(:mod:`.observation`), several scenes in one batch (:mod:`.multi`), the ZARA replay crowd (:mod:`.replay`)
and the thin torchrl env (:mod:`.nav_env`). The scripted robots are :mod:`idc.controllers`.
"""

import idc.sim  # noqa: F401  (sets the numba cache directory before any kernel here is compiled)
