"""Environments of the CIIRL loop in a worker process (``irl.workers = 1``), so that two cores step envs.

The loop's time is the numpy simulator's, in one process (docs/DEVIATIONS.md, "where the time goes"). With
``irl.workers = 1`` the random-walk TE's envs (forward RL and sampling: the costliest, its 15 walkers respawn
by rejection sampling), and the sampling env of the last GOED scene, live in one child process. The main
process steps the other envs meanwhile. A forward-RL iteration sends the actor's weights, both processes
collect their batches at the same time, and the child's batch comes back through a pipe. The gradient step,
GAE, the monitor and the reward update stay in the main process. The reward net's weights are sent at the
start of every round (:meth:`EnvWorker.load_reward`), because the child's envs compute R_θ(σ) in their step.

Randomness: the child's collector and sampler draw their actions from the child's global torch RNG, re-seeded
by every request from a seed the main process draws from the loop's generator. Its envs are seeded by the same
functions of (seed, round) as in the main process. A run is therefore a function of its seed, and a resumed
run repeats an uninterrupted one. It is not the same run as ``irl.workers = 0``, because the actions are drawn
from another stream.

A :class:`RemoteEnv` stands in for a :class:`idc.algos.irl.envs.TaskNavEnv` in :class:`idc.algos.irl.envs.IrlEnvs`.
:func:`idc.algos.irl.forward_rl.forward_rl` and :func:`idc.algos.irl.ciirl.irl_round` send requests to it (``begin_*``)
before stepping their local envs and collect the answers (``end_*``) afterwards.
"""

from __future__ import annotations

import contextlib
import signal
import traceback
from typing import Any

import torch

from idc.errors import IdcError

__all__ = ["EnvWorker", "RemoteEnv", "WorkerError"]


class WorkerError(IdcError):
    """The IRL env worker failed or died."""


# ------------------------------------------------------------------------------------------ child side
def _serve(conn, cfg, names: list[str], setup) -> None:  # pragma: no cover - runs in the child process
    """The child's loop: build the reward net, actor, envs ``names`` of ``cfg`` and the episode sampler with
    ``setup(cfg, names)`` (a picklable callable, :func:`idc.algos.irl.envs.worker_setup`: this module imports
    no IRL code), then
    answer requests until ``close``. Errors are sent back as one line; the child keeps serving. Ctrl-C is
    the main process's to handle (it closes the child), so the child ignores SIGINT."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    torch.set_num_threads(1)
    from idc.algos.rl.rollout import batch_collector

    try:
        net, actor, envs, sample_episodes = setup(cfg, names)
    except Exception as exc:  # noqa: BLE001 - any failure goes back to the main process as one line
        conn.send(("error", f"building the envs: {type(exc).__name__}: {exc}"))
        return
    conn.send(("ok", {n: int(e.batch_size[0]) for n, e in envs.items()}))
    iters: dict[str, Any] = {}
    collectors: dict[str, Any] = {}

    def load(weights: dict) -> None:
        if weights.get("actor") is not None:
            actor.load_state_dict(weights["actor"])
        if weights.get("reward") is not None:
            net.load_state_dict(weights["reward"])

    while True:
        try:
            cmd, kw = conn.recv()
        except EOFError:
            return
        try:
            if cmd == "close":
                for c in collectors.values():
                    c.shutdown(close_env=False)
                conn.send(("ok", None))
                return
            load(kw.pop("weights", {}))
            if cmd == "load":
                conn.send(("ok", None))
                continue
            env = envs[kw.pop("name")]
            if "torch_seed" in kw:
                torch.manual_seed(int(kw.pop("torch_seed")))
            if cmd == "collect_start":
                env.set_seed(int(kw["env_seed"]))
                frames = int(env.batch_size[0]) * int(kw["steps"])
                c = batch_collector(env, actor, frames, total_frames=frames * int(kw["iterations"]))
                collectors[id(env)], iters[id(env)] = c, iter(c)
                out = None
            elif cmd == "collect_next":
                out = next(iters[id(env)])
            elif cmd == "collect_stop":
                collectors.pop(id(env)).shutdown(close_env=False)
                iters.pop(id(env))
                out = None
            elif cmd == "sample":
                out = sample_episodes(env, actor, int(kw["seed"]), max_steps=kw["max_steps"])
            else:
                raise ValueError(f"unknown request {cmd!r}")
            conn.send(("ok", out))
        except Exception as exc:  # noqa: BLE001 - reported to the main process, which raises WorkerError
            last = traceback.extract_tb(exc.__traceback__)[-1]
            conn.send(("error", f"{cmd}: {type(exc).__name__}: {exc} ({last.filename}:{last.lineno})"))


# ------------------------------------------------------------------------------------------ main side
class EnvWorker:
    """One child process holding the envs ``names`` of ``cfg`` (forked from the project's forkserver,
    :func:`idc.launch.process_context`).

    Requests are sent with :meth:`send` and answered in order by :meth:`recv`; a failure in the child or its
    death raises :class:`WorkerError` with one line. :meth:`close` ends the child (also at garbage
    collection, and the child is a daemon, so it never outlives the run)."""

    def __init__(self, cfg, names: list[str], setup, timeout: float = 600.0):
        from idc.launch import process_context

        ctx = process_context()
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, cfg, list(names), setup), daemon=True,
                                 name="idc-irl-envs")
        self._proc.start()
        child.close()
        self._timeout = float(timeout)
        self._pending = 0
        self.batch_sizes: dict[str, int] = self._answer()

    def _died(self) -> str:
        msg = f"irl worker process ended unexpectedly (exit code {self._proc.exitcode})"
        if "batch_sizes" not in self.__dict__:  # it died before its first answer
            msg += ("; a Python script that runs the IRL stage with irl.workers=1 must start it under "
                    "'if __name__ == \"__main__\":' (the worker is started by a forkserver), or set irl.workers=0")
        return msg

    def send(self, cmd: str, **kw) -> None:
        try:
            self._conn.send((cmd, kw))
        except (BrokenPipeError, OSError):
            raise WorkerError(self._died()) from None
        self._pending += 1

    def recv(self):
        self._pending -= 1
        return self._answer()

    def _answer(self):
        try:
            if not self._conn.poll(self._timeout):
                raise WorkerError(f"irl worker process gave no answer within {self._timeout:.0f} s")
            status, out = self._conn.recv()
        except (EOFError, ConnectionResetError, OSError):
            self._proc.join(5)
            raise WorkerError(self._died()) from None
        if status != "ok":
            raise WorkerError(f"irl worker process: {out}")
        return out

    def load_reward(self, net) -> None:
        """Send the reward net's weights (the child's envs compute R_θ(σ) in their step); waits."""
        self.send("load", weights={"reward": net.state_dict()})
        self.recv()

    def close(self) -> None:
        if self._proc.is_alive():
            try:
                while self._pending > 0:  # drain answers of requests cut short by an error
                    self.recv()
                self._conn.send(("close", {}))
                self._answer()
            except (WorkerError, OSError):
                pass
            self._proc.join(10)
            if self._proc.is_alive():
                self._proc.terminate()
        self._conn.close()

    def __del__(self):  # pragma: no cover - best effort
        with contextlib.suppress(AttributeError, OSError, ValueError):  # half-built or already closed
            if self._proc.is_alive():
                self._proc.terminate()


class RemoteEnv:
    """Main-process stand-in for the env ``name`` living in ``worker``: the requests of the loop, each split
    into ``begin_*`` (send, returns at once) and ``end_*`` (wait for the answer)."""

    def __init__(self, worker: EnvWorker, name: str):
        self.worker, self.name = worker, name
        self.B = worker.batch_sizes[name]
        self._seed: int | None = None

    def set_seed(self, seed: int) -> None:
        """Seed used by the next :meth:`begin_collect` (as ``TaskNavEnv.set_seed`` before a round)."""
        self._seed = int(seed)

    @staticmethod
    def _weights(actor=None, reward=None) -> dict:
        return {"actor": None if actor is None else actor.state_dict(),
                "reward": None if reward is None else reward.state_dict()}

    def begin_collect(self, steps: int, iterations: int, torch_seed: int) -> None:
        if self._seed is None:
            raise RuntimeError(f"{self.name}: set_seed before begin_collect")
        self.worker.send("collect_start", name=self.name,
                         env_seed=self._seed, steps=int(steps), iterations=int(iterations),
                         torch_seed=int(torch_seed))

    def end_collect_start(self) -> None:
        self.worker.recv()

    def begin_next(self, actor) -> None:
        self.worker.send("collect_next", name=self.name, weights=self._weights(actor=actor))

    def end_next(self):
        return self.worker.recv()

    def begin_stop(self) -> None:
        self.worker.send("collect_stop", name=self.name)

    def end_stop(self) -> None:
        self.worker.recv()

    def begin_sample(self, actor, seed: int, max_steps: int | None, torch_seed: int) -> None:
        self.worker.send("sample", name=self.name, weights=self._weights(actor=actor),
                         seed=int(seed), max_steps=max_steps, torch_seed=int(torch_seed))

    def end_sample(self):
        return self.worker.recv()
