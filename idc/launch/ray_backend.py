"""``launcher=ray``: run independent work units as Ray tasks, results in submission order.

* :func:`session` connects to the cluster at ``launcher.ray.address`` (``ray.init(address=...)``; ``auto``
  finds a cluster started on this machine with ``ray start``) or, when it is null, starts a new local cluster
  in this process (``address="local"``) with ``launcher.ray.num_cpus`` CPUs, no dashboard and Ray's own
  logging at WARNING; it shuts down only what it started. Before connecting to ``host:port`` it checks that
  something listens there (``ray.init`` would retry for minutes). If Ray is already initialised in this
  process (a test fixture, a notebook) that session is reused and left running.
* :func:`map_ordered` submits ``fn(item)`` for every item as a Ray task that reserves
  ``launcher.ray.cpus_per_task`` CPUs, shows a rich progress bar while results come back (``ray.wait``) and
  returns them in the order of ``items``. A task that raised an :class:`~idc.errors.IdcError` re-raises
  that error here (one line, no remote traceback), after cancelling the tasks still pending.

Nothing here decides what a result is: callers map module-level functions whose results depend only on
their arguments (an eval chunk and its seeds, a training config and its seed), so a Ray run equals the local
run. Library code: Ray's task API (``ray.remote``, ``ray.wait``, ``ray.get``, ``ray.cancel``).
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterator, Sequence

from idc.errors import IdcError


class RayNotInstalledError(IdcError):
    """``launcher=ray`` without the optional Ray dependency."""


class RayLaunchError(IdcError):
    """Ray could not start or reach the cluster, or a task died outside idc's code."""


def require_ray():
    """The ``ray`` module, or a one-line :class:`RayNotInstalledError`."""
    try:
        import ray
    except ImportError:
        raise RayNotInstalledError("launcher=ray needs Ray, which is not installed: "
                                   "pip install 'idc[ray]' (or use launcher=local)") from None
    return ray


def _one_line(exc: BaseException, n: int = 300) -> str:
    return " ".join(str(exc).split())[:n]


@contextlib.contextmanager
def session(cfg) -> Iterator[object]:
    """A connected Ray (the module), for the duration of the block; see the module docstring."""
    ray = require_ray()
    rc = cfg.launcher.ray
    if ray.is_initialized():
        yield ray
        return
    kwargs = {"include_dashboard": False, "logging_level": logging.WARNING, "log_to_driver": rc.log_to_driver}
    if rc.address is None:
        kwargs["num_cpus"] = rc.num_cpus
        # Ray's notice that it enabled token authentication for the new local cluster (~/.ray/auth_token)
        logging.getLogger("ray._private.authentication.authentication_token_setup").setLevel(logging.ERROR)
    if rc.address:
        _check_reachable(rc.address)
    try:
        # "local": always a new cluster, never one that RAY_ADDRESS or /tmp/ray/ray_current_cluster points at
        ray.init(address=rc.address or "local", **kwargs)
    except Exception as exc:  # noqa: BLE001 - Ray raises ConnectionError, RuntimeError, ValueError, ...
        if rc.address:
            raise RayLaunchError(
                f"could not reach the Ray cluster at launcher.ray.address={rc.address}: {_one_line(exc)} "
                "(is `ray start --head` running there, and does this machine have the cluster's token: "
                "RAY_AUTH_MODE=token with ~/.ray/auth_token copied from the head? docs/RAY.md)") from None
        raise RayLaunchError(f"could not start a local Ray cluster: {_one_line(exc)}") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """Fail fast when nothing listens at ``host:port`` (``ray.init`` would retry for minutes)."""
    import socket

    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        return  # "auto" or a form Ray resolves itself
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise RayLaunchError(f"nothing answers at launcher.ray.address={address} ({_one_line(exc, 120)}); "
                             "start the head node there with `ray start --head --port=<port>` "
                             "(docs/RAY.md)") from None


def cluster_cpus(ray) -> int:
    """CPUs of the connected cluster (all nodes)."""
    return int(ray.cluster_resources().get("CPU", 0))


def map_ordered(ray, fn: Callable, items: Sequence, cpus_per_task: float = 1.0, label: str = "ray",
                unit: str = "done", size: Callable[[object], int] | None = None,
                show_progress: bool = True) -> list:
    """``[fn(item) for item in items]`` as Ray tasks (``fn`` module-level, items picklable); in order.

    ``size(item)`` is the progress-bar weight of an item (default 1), e.g. the episodes of an eval chunk.
    """
    from idc.launch import progress_bar

    items = list(items)
    if not items:
        return []
    weight = size or (lambda _: 1)
    if cpus_per_task <= 0:
        raise IdcError(f"launcher.ray.cpus_per_task={cpus_per_task} must be > 0")
    remote = ray.remote(fn).options(num_cpus=cpus_per_task, max_retries=0)
    refs = [remote.remote(it) for it in items]
    index = {ref: k for k, ref in enumerate(refs)}
    out: list = [None] * len(items)
    progress = progress_bar(label, unit) if show_progress else contextlib.nullcontext()
    pending = list(refs)
    with progress as prog:
        task = (prog.add_task(f"Ray, {cluster_cpus(ray)} CPU(s)", total=sum(weight(it) for it in items))
                if show_progress else None)
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                for ref in ready:
                    k = index[ref]
                    out[k] = _get(ray, ref)
                    if show_progress:
                        prog.advance(task, weight(items[k]))
        except BaseException:
            for ref in pending:
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)
            raise
    return out


def _get(ray, ref):
    """``ray.get(ref)`` with idc's own errors unwrapped from Ray's task error."""
    from ray.exceptions import RayError, RayTaskError

    try:
        return ray.get(ref)
    except RayTaskError as exc:
        cause = getattr(exc, "cause", None)
        if isinstance(cause, IdcError):
            raise cause from None
        raise
    except RayError as exc:  # worker died, node lost, object lost
        raise RayLaunchError(f"a Ray task failed outside idc: {_one_line(exc)}") from None
