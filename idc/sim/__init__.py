"""The physics, taking parameters only: the FMWR (:mod:`.fmwr`), the point mass (:mod:`.point_mass`), the crowd
models (:mod:`.crowd`, one file per model), the scene geometry with walls, ray casts and swept contacts
(:mod:`.scene`) and the compiled motion of one decision (:mod:`.motion`).

The physics kernels are compiled by numba with ``cache=True``. numba keys a cached kernel on its own source
file only, and the kernels here inline functions of other files (``motion.control_steps`` inlines the FMWR's
RK4 and the scene's swept-wall test), so an edit of one file could leave a stale kernel cached for another.
Unless ``NUMBA_CACHE_DIR`` is set, the cache therefore lives in a directory named after a hash of the kernel
files (``<user cache>/idc-numba/<hash>``): any edit of them compiles afresh.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

_KERNEL_FILES = ("fmwr.py", "scene.py", "motion.py", "crowd/base.py", "crowd/random_walk.py",
                 "crowd/social_force.py")


def _cache_dir() -> Path:
    here = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for name in _KERNEL_FILES:
        h.update((here / name).read_bytes())
    for base in (os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache", tempfile.gettempdir()):
        path = Path(base) / "idc-numba" / h.hexdigest()[:16]
        try:
            path.mkdir(parents=True, exist_ok=True)
            return path
        except OSError:  # not writable: next candidate
            continue
    return Path(tempfile.mkdtemp(prefix="idc-numba-"))


if not os.environ.get("NUMBA_CACHE_DIR"):
    import numba

    numba.config.CACHE_DIR = str(_cache_dir())
