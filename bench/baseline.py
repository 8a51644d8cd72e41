"""Run a benchmark against an older commit of idc, in a subprocess, for a same-run baseline.

``tree(rev)`` exports the commit's files (``git archive``, no checkout or worktree is touched) into the temp
directory once; ``run(script, args, rev)`` runs ``script`` (this checkout's benchmark file, so both sides
measure the same thing) with the old tree first on ``PYTHONPATH`` and returns the JSON object it prints on its
last line. The benchmark must only use interfaces the old commit has.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def tree(rev: str) -> Path:
    """The files of commit ``rev`` under the temp directory (exported once, reused)."""
    sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", f"{rev}^{{commit}}"], check=True,
                         capture_output=True, text=True).stdout.strip()
    out = Path(tempfile.gettempdir()) / f"idc-bench-{sha[:12]}"
    if not (out / "idc" / "__init__.py").exists():
        tmp = Path(tempfile.mkdtemp(prefix=f"idc-bench-{sha[:12]}-"))
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", sha], check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=archive, check=True)
        try:
            tmp.rename(out)
        except OSError:  # exported meanwhile by another run
            pass
    return out


#: run a script with the editable install's import finder removed: a module the old tree lacks (e.g.
#: ``idc.params`` at 27a2fd9) must be an ImportError there (the benchmarks' fallbacks for the old APIs), not
#: the current checkout's module found by the finder of ``pip install -e``
_BOOT = ("import os, runpy, sys; sys.meta_path[:] = [f for f in sys.meta_path if not str(getattr(f, '__module__', ''))"
         ".startswith('__editable__')]; sys.argv = sys.argv[1:]; sys.path[0] = os.path.dirname(sys.argv[0]); "
         "runpy.run_path(sys.argv[0], run_name='__main__')")


def run(script: str | Path, args: list[str], rev: str) -> dict:
    """Run ``script args`` with commit ``rev``'s idc on the path (and only it); the JSON of its last stdout line."""
    env = {**os.environ, "PYTHONPATH": str(tree(rev))}
    proc = subprocess.run([sys.executable, "-c", _BOOT, str(script), *args], env=env, capture_output=True, text=True,
                          check=False, cwd=str(ROOT))
    if proc.returncode != 0:
        raise SystemExit(f"baseline run at {rev} failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])
