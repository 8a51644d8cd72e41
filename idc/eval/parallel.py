"""Run evaluation chunks over the available cores with a process pool, behind a rich progress bar.

Each work unit is a :class:`idc.eval.runner.ChunkJob` (up to ``eval.batch_size`` seeded episodes of one
scene and policy, stepped in one simulator). The chunking is fixed by the config, and every episode draws
only from its own seeded generator, so :func:`run_jobs` returns the same rows for any ``workers``; only the
measured decision times differ. Workers are forked from a fresh ``forkserver`` process that has imported
the simulator, torch and matplotlib once (safe with torch whatever threads the parent has started, and
the figure pool reuses it), and each is pinned to one BLAS/OpenMP/torch thread, which is also what
"single-threaded" computation time means in Table 1.

With ``launcher=ray`` (conf/launcher/ray.yaml) the same jobs run as Ray tasks instead
(:func:`idc.launch.ray_backend.map_ordered`), one CPU and one thread each, on a local or remote Ray cluster;
results come back to this process in job order, so the rows are again those of a sequential run.

Library code: :class:`concurrent.futures.ProcessPoolExecutor`, Ray's task API and :mod:`rich.progress`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

from idc.eval.runner import ChunkJob, EpisodeResult, run_chunk

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def resolve_workers(workers: int, n_jobs: int) -> int:
    """``workers`` (0 = all available cores), never more than the number of jobs."""
    w = available_cores() if workers <= 0 else int(workers)
    return max(1, min(w, n_jobs))


def _context():
    from idc.launch import process_context

    return process_context()


def _init_worker() -> None:
    for v in _THREAD_VARS:
        os.environ[v] = "1"
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # torch is only needed by learned policies
        pass


@contextlib.contextmanager
def _single_threaded_env() -> Iterator[None]:
    """Children inherit the environment at spawn: one BLAS/OpenMP thread per worker."""
    old = {v: os.environ.get(v) for v in _THREAD_VARS}
    os.environ.update({v: "1" for v in _THREAD_VARS})
    try:
        yield
    finally:
        for v, val in old.items():
            if val is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = val


def _progress(label: str, unit: str = "episodes"):
    from idc.launch import progress_bar

    return progress_bar(label, unit)


def run_chunk_single_threaded(job: ChunkJob) -> list[EpisodeResult]:
    """:func:`run_chunk` pinned to one torch/BLAS thread (the Ray task body; Ray sets OMP_NUM_THREADS)."""
    _init_worker()
    return run_chunk(job)


def launcher_of(jobs: Sequence[ChunkJob], launcher=None):
    """``launcher`` (a :class:`idc.config.LauncherConfig`), or else the one in the jobs' config."""
    if launcher is None and jobs:
        launcher = getattr(jobs[0].cfg, "launcher", None)
    return launcher


def describe(launcher, workers: int, n_jobs: int) -> str:
    """Where :func:`run_jobs` runs, for messages: ``"2 worker(s)"`` or ``"Ray (local cluster)"``."""
    if launcher is not None and launcher.name == "ray":
        return f"Ray ({launcher.ray.address or 'local cluster'})"
    return f"{resolve_workers(workers, n_jobs)} worker(s)"


def _portable(job: ChunkJob) -> ChunkJob:
    """``job`` with its learned policy file as an absolute path: Ray workers run in other directories."""
    if job.spec.path is None:
        return job
    spec = dataclasses.replace(job.spec, path=str(Path(job.spec.path).expanduser().resolve()))
    return dataclasses.replace(job, spec=spec)


def run_jobs_ray(jobs: Sequence[ChunkJob], launcher, label: str = "eval",
                 show_progress: bool = True) -> list[list[EpisodeResult]]:
    """Results of every job as Ray tasks on the cluster of ``launcher.ray``, in the order of ``jobs``."""
    from types import SimpleNamespace

    from idc.launch import ray_backend

    if not jobs:
        return []
    jobs = [_portable(j) for j in jobs]
    with ray_backend.session(SimpleNamespace(launcher=launcher)) as ray:
        return ray_backend.map_ordered(ray, run_chunk_single_threaded, jobs, launcher.ray.cpus_per_task,
                                       label=label, unit="episodes", size=lambda j: len(j.episodes),
                                       show_progress=show_progress)


def run_jobs(jobs: Sequence[ChunkJob], workers: int = 0, label: str = "eval",
             show_progress: bool = True, launcher=None) -> list[list[EpisodeResult]]:
    """Results of every job, in the order of ``jobs``. ``workers`` = 1 runs in this process.

    ``launcher`` (default: ``jobs[0].cfg.launcher``) with ``name == "ray"`` runs the jobs on Ray
    (:func:`run_jobs_ray`; ``workers`` is then ignored: the cluster's CPUs decide)."""
    jobs = list(jobs)
    launcher = launcher_of(jobs, launcher)
    if launcher is not None and launcher.name == "ray":
        return run_jobs_ray(jobs, launcher, label=label, show_progress=show_progress)
    if launcher is not None and launcher.name != "local":
        from idc.errors import ConfigError

        raise ConfigError(f"launcher.name='{launcher.name}' is not a launcher (valid: local, ray)")
    n_workers = resolve_workers(workers, len(jobs))
    total = sum(len(j.episodes) for j in jobs)
    results: list[list[EpisodeResult] | None] = [None] * len(jobs)
    progress = _progress(label) if show_progress else contextlib.nullcontext()
    with progress as prog:
        task = prog.add_task(f"{n_workers} worker(s)", total=total) if show_progress else None

        def done(k: int, res: list[EpisodeResult]) -> None:
            results[k] = res
            if show_progress:
                prog.advance(task, len(res))

        if n_workers == 1:
            for k, job in enumerate(jobs):
                done(k, run_chunk(job))
        else:
            with _single_threaded_env(), ProcessPoolExecutor(
                    n_workers, mp_context=_context(), initializer=_init_worker) as pool:
                futures = {pool.submit(run_chunk, job): k for k, job in enumerate(jobs)}
                pending = set(futures)
                try:
                    while pending:
                        finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                        for f in finished:
                            done(futures[f], f.result())
                except BaseException:
                    for f in pending:
                        f.cancel()
                    raise
    return results  # type: ignore[return-value]


def run_calls(calls: Sequence[tuple], workers: int = 0, label: str = "figures",
              show_progress: bool = True) -> list:
    """``[fn(*args) for fn, *args in calls]`` over a process pool (module-level ``fn``, picklable args);
    results in the order of ``calls``. Used for figures and GIFs, which are independent of each other."""
    calls = list(calls)
    if not calls:
        return []
    n_workers = resolve_workers(workers, len(calls))
    out: list = [None] * len(calls)
    progress = _progress(label, "done") if show_progress else contextlib.nullcontext()
    with progress as prog:
        task = prog.add_task(f"{n_workers} worker(s)", total=len(calls)) if show_progress else None
        if n_workers == 1:
            for k, (fn, *args) in enumerate(calls):
                out[k] = fn(*args)
                if show_progress:
                    prog.advance(task)
            return out
        with _single_threaded_env(), ProcessPoolExecutor(
                n_workers, mp_context=_context(), initializer=_init_worker) as pool:
            futures = {pool.submit(fn, *args): k for k, (fn, *args) in enumerate(calls)}
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in finished:
                    out[futures[f]] = f.result()
                    if show_progress:
                        prog.advance(task)
    return out
