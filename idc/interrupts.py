"""Ctrl-C (SIGINT) and SIGTERM in an ``idc`` command: both stop the command the same way, with one line
saying what was kept (:func:`idc.cli.main`); exit 130 for SIGINT, 143 for SIGTERM.

Python's own Ctrl-C handler raises ``KeyboardInterrupt`` wherever the main thread happens to be. Where Python
ignores exceptions, in a weakref callback (importlib's module-lock callback ``cb`` runs at the end of every
import) or a ``__del__``, the interrupt is lost and the command runs on. So the handler here, installed
before the command's heavy imports (:func:`install`, from ``idc/cli.py``'s first lines), records the signal
and raises :class:`Interrupted`; if Python swallows it (``sys.unraisablehook`` sees it), it is raised again
10 ms later (``SIGALRM``) at the next point where Python runs code, until it is on its way (being handled up
the stack) or :func:`idc.cli.main` has it. A second signal while the first is on its way changes nothing: the
stop is already under way, and its clean-up (the checkpoint, the unfinished output folders) is not cut.

Standard library only: this module is imported before anything else of a command.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from typing import ClassVar

#: the signals that stop a command, and their exit codes (128 + the signal number, as a shell reports them)
STOP_SIGNALS = {signal.SIGINT: 130, signal.SIGTERM: 143}
#: how long after a swallowed interrupt it is raised again (s)
RETRY_S = 0.01


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived; a ``KeyboardInterrupt``, so every clean-up that runs on Ctrl-C runs on both."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    @property
    def exit_code(self) -> int:
        return STOP_SIGNALS.get(self.signum, 128 + self.signum)


class _State:
    pid: int | None = None  # the process the handlers belong to (a forked child gets Python's defaults back)
    pending: int | None = None  # the signal that stops this command
    seen = False  # idc.cli.main has the interrupt: nothing more to raise
    in_hook = False
    saved: ClassVar[dict[int, object]] = {}  # the handlers before install() (SIGALRM's once a retry was armed)
    saved_hook = None


def install() -> bool:
    """Handle SIGINT and SIGTERM in this process as described above, if this is the main thread of a command;
    whether it installed them now (``False``: already installed, not the main thread, or a multiprocessing
    worker). :func:`restore` undoes it."""
    if _State.pid == os.getpid() or threading.current_thread() is not threading.main_thread():
        return False
    mp = sys.modules.get("multiprocessing")
    if mp is not None and mp.parent_process() is not None:
        return False  # a worker process (spawn, forkserver) re-running the idc script: its parent handles them
    # a signal ignored from the start stays ignored (SIGINT in a job a script started in the background)
    _State.saved = {s: h for s in STOP_SIGNALS if (h := signal.getsignal(s)) is not signal.SIG_IGN}
    _State.saved_hook = sys.unraisablehook
    _State.pid, _State.pending, _State.seen = os.getpid(), None, False
    for s in _State.saved:
        signal.signal(s, _handle)
    sys.unraisablehook = _unraisable
    return True


def restore() -> None:
    """Put back what :func:`install` replaced (for a command run in-process, e.g. by a test)."""
    if _State.pid != os.getpid():
        return
    if signal.SIGALRM in _State.saved:
        signal.setitimer(signal.ITIMER_REAL, 0)
    _put_back()


def _put_back() -> None:
    for s, handler in _State.saved.items():
        signal.signal(s, handler if handler is not None else signal.SIG_DFL)
    sys.unraisablehook = _State.saved_hook or sys.__unraisablehook__
    _State.saved, _State.saved_hook, _State.pid = {}, None, None


def received() -> int | None:
    """The stop signal this command received, if any."""
    return _State.pending


def exit_code(exc: BaseException | None = None) -> int:
    """The exit code of an interrupted command: 143 after SIGTERM, else 130."""
    signum = getattr(exc, "signum", None) or _State.pending
    return STOP_SIGNALS.get(signum, 130)


def seen() -> None:
    """:func:`idc.cli.main` has the interrupt: raise it no more."""
    _State.seen = True
    if signal.SIGALRM in _State.saved and _State.pid == os.getpid():
        signal.setitimer(signal.ITIMER_REAL, 0)


def on_its_way() -> bool:
    """Whether an interrupt is being handled up the stack (an ``except``, ``finally`` or ``__exit__`` it runs),
    as such or as the cause or context of another exception."""
    exc, hops = sys.exception(), 0
    while exc is not None and hops < 20:
        if isinstance(exc, KeyboardInterrupt):
            return True
        exc, hops = exc.__cause__ or exc.__context__, hops + 1
    return False


def _handle(signum, frame) -> None:
    if _State.pid != os.getpid():  # a forked child that kept the handler: Python's default behaviour
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)
        return
    if _State.pending is None:
        _State.pending = signum
    if _State.seen or on_its_way():
        return
    raise Interrupted(_State.pending)


def _retry(signum, frame) -> None:
    if _State.pending is None or _State.seen or _State.pid != os.getpid():
        return
    if _State.in_hook:
        signal.setitimer(signal.ITIMER_REAL, RETRY_S)
        return
    if not on_its_way():
        raise Interrupted(_State.pending)


def _unraisable(unraisable) -> None:
    """An interrupt raised where Python ignores exceptions is raised again shortly, silently; anything else
    goes to the previous hook."""
    if not (isinstance(unraisable.exc_value, KeyboardInterrupt) and _State.pending is not None
            and not _State.seen and _State.pid == os.getpid()
            and threading.current_thread() is threading.main_thread()):
        (_State.saved_hook or sys.__unraisablehook__)(unraisable)
        return
    _State.in_hook = True
    try:
        if signal.SIGALRM not in _State.saved:
            _State.saved[signal.SIGALRM] = signal.signal(signal.SIGALRM, _retry)
        signal.setitimer(signal.ITIMER_REAL, RETRY_S)
    finally:
        _State.in_hook = False


def _after_fork_in_child() -> None:
    if _State.pid is not None:
        _put_back()


os.register_at_fork(after_in_child=_after_fork_in_child)
