"""The physics, taking parameters only: the FMWR (:mod:`.fmwr`), the point mass (:mod:`.point_mass`), the crowd
models (:mod:`.crowd`, one file per model), the scene geometry with walls, ray casts and swept contacts
(:mod:`.scene`) and the compiled motion of one decision (:mod:`.motion`).

The physics kernels are compiled by numba with ``cache=True``. numba keys a cached kernel on its own source
file only, and the kernels here inline functions of other files (``motion.control_steps`` inlines the FMWR's
RK4 and the scene's swept-wall test), so an edit of one file could leave a stale kernel cached for another.
Unless ``NUMBA_CACHE_DIR`` is set, the cache therefore lives in a directory named after a hash of the kernel
files (``<user cache>/idc-numba/<hash>``): any edit of them compiles afresh. In that directory a kernel of
``idc/<folder>/<file>.py`` is filed under ``idc_<folder>`` (numba's own locator files it under a hash of the
folder's absolute path) and is valid while its file's content is the same, wherever the checkout is: another
clone, DVC's temporary workspace of ``dvc exp run --temp`` or a test's copy of the project loads the kernels
compiled already instead of compiling them again (~15-45 s per stage process).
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


def _package_locator():
    """numba's locator of ``numba.config.CACHE_DIR``, for idc's own files only, keyed on the file's folder
    relative to the package and on the file's content (the sha256 of its bytes, as numba >= 0.61 does itself;
    older versions stamp with the modification time, which a copy keeps), not on its absolute path."""
    from numba.core.caching import UserProvidedCacheLocator

    package = Path(__file__).resolve().parent.parent  # the idc package

    class PackageCacheLocator(UserProvidedCacheLocator):
        def __init__(self, py_func, py_file):
            super().__init__(py_func, py_file)
            rel = Path(py_file).resolve().parent.relative_to(package.parent)
            self._cache_path = os.path.join(numba.config.CACHE_DIR, "_".join(rel.parts))

        def get_source_stamp(self):
            return hashlib.sha256(Path(self._py_file).read_bytes()).hexdigest()

        @classmethod
        def from_function(cls, py_func, py_file):
            if not Path(py_file).resolve().is_relative_to(package):
                return None  # another package's kernel: numba's own locators
            return super().from_function(py_func, py_file)

    return PackageCacheLocator


if not os.environ.get("NUMBA_CACHE_DIR"):
    import numba
    from numba.core import caching

    numba.config.CACHE_DIR = str(_cache_dir())
    impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl  # renamed in numba 0.61
    impl._locator_classes.insert(0, _package_locator())
