"""Aggregates over training seeds with rliable (Agarwal et al., "Deep RL at the edge of the statistical
precipice", NeurIPS 2021): the interquartile mean (IQM) of a score matrix of shape (runs, tasks) and its 95 %
stratified-bootstrap confidence interval, and the same at every point of a learning curve.

* :func:`iqm_ci` — ``rliable.metrics.aggregate_iqm`` and ``rliable.library.get_interval_estimates`` (percentile
  intervals over ``reps`` resamples of the runs within each task) on a (runs, tasks) matrix;
* :func:`curve_iqm_ci` — the same on a (runs, points) curve matrix, given to rliable as (runs, 1 task, points):
  its bootstrap resamples the runs independently at every point, as rliable's own sample-efficiency curves do.
  The statistic is the IQM of each point (``scipy.stats.trim_mean`` along the runs, the function
  ``aggregate_iqm`` calls), computed for all points in one call instead of a Python loop over them.

Determinism: rliable's ``StratifiedBootstrap.update_indices`` draws the resample indices with
``np.random.choice``, numpy's global generator (the ``random_state`` it accepts reaches only arch's own
generator, which those indices never use). :func:`seeded` seeds that generator for the call and puts its
state back afterwards, so the same matrix, ``reps`` and ``seed`` give the same interval bit for bit, and no
other code in the process sees the global generator move.

Import: rliable 1.2 requires arch < 8, and arch 7's top-level ``__init__`` imports ``arch.univariate``, which
fails under pandas 3 (``TypeError: deprecate_kwarg() missing 1 required positional argument``). rliable uses
only ``arch.bootstrap``, which imports cleanly, so :func:`_rliable` registers the ``arch`` package without
running its ``__init__`` when, and only when, the plain import fails with that error.
"""

from __future__ import annotations

import contextlib
import importlib.util
import sys
from collections.abc import Iterator

import numpy as np

CI_SIZE = 0.95  # coverage of every interval


def _arch_without_univariate() -> None:
    """Make ``import arch.bootstrap`` work when arch's ``__init__`` cannot run (see the module docstring)."""
    try:
        import arch  # noqa: F401
        return
    except TypeError as exc:
        if "deprecate_kwarg" not in str(exc):
            raise
    for name in [m for m in sys.modules if m == "arch" or m.startswith("arch.")]:
        del sys.modules[name]  # the half-imported package and submodules of the failed import
    spec = importlib.util.find_spec("arch")
    sys.modules["arch"] = importlib.util.module_from_spec(spec)  # __path__ set, __init__ not run


def _rliable():
    """``(rliable.library, rliable.metrics)``."""
    if "rliable.library" not in sys.modules:
        _arch_without_univariate()
    from rliable import library, metrics

    return library, metrics


@contextlib.contextmanager
def seeded(seed: int) -> Iterator[None]:
    """Seed numpy's global generator (which rliable's bootstrap draws from) for the body; restore it after."""
    state = np.random.get_state()
    np.random.seed(int(seed))
    try:
        yield
    finally:
        np.random.set_state(state)


def iqm(scores) -> float:
    """``rliable.metrics.aggregate_iqm`` of a (runs, tasks) matrix (a 1-D array is one task)."""
    _, metrics = _rliable()
    return float(metrics.aggregate_iqm(_matrix(scores)))


def _matrix(scores) -> np.ndarray:
    a = np.asarray(scores, dtype=float)
    return a[:, None] if a.ndim == 1 else a


def iqm_ci(scores, reps: int, seed: int) -> tuple[float, float, float]:
    """(IQM, CI low, CI high) of a (runs, tasks) matrix (or a 1-D array of runs): the 95 % percentile interval
    of ``reps`` stratified bootstrap resamples of the runs, seeded with ``seed``."""
    library, metrics = _rliable()
    m = _matrix(scores)
    if m.shape[0] == 0 or not np.isfinite(m).all():
        raise ValueError(f"iqm_ci needs at least one run and finite scores, got shape {m.shape}")
    with seeded(seed):
        point, interval = library.get_interval_estimates(
            {"x": m}, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=int(reps),
            confidence_interval_size=CI_SIZE)
    return float(point["x"][0]), float(interval["x"][0, 0]), float(interval["x"][1, 0])


def _iqm_per_point(s: np.ndarray) -> np.ndarray:
    """The IQM of every point of a (runs, 1, points) array: ``aggregate_iqm(s[..., t])`` for each t."""
    from scipy import stats

    return stats.trim_mean(s.reshape(-1, s.shape[-1]), proportiontocut=0.25, axis=0)


def curve_iqm_ci(curves, reps: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(IQM, CI low, CI high), each of shape (points,), of a (runs, points) matrix of curves aligned on the same
    points; every point's interval resamples the runs (rliable, ``reps`` resamples, seeded with ``seed``)."""
    library, _ = _rliable()
    m = np.asarray(curves, dtype=float)
    if m.ndim != 2 or m.shape[0] == 0 or m.shape[1] == 0 or not np.isfinite(m).all():
        raise ValueError(f"curve_iqm_ci needs a finite (runs, points) matrix, got shape {m.shape}")
    with seeded(seed):
        point, interval = library.get_interval_estimates(
            {"x": m[:, None, :]}, _iqm_per_point, reps=int(reps), confidence_interval_size=CI_SIZE)
    return point["x"], interval["x"][0], interval["x"][1]
