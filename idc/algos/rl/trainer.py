"""A2C / PPO training of the navigation policy on torchrl (MODEL.md §9), with exact resume.

Pieces (all torchrl / tensordict unless noted):

* env: :class:`ResumableNavEnv`, the batched :class:`idc.envs.nav_env.NavEnv` (``algo.num_envs`` episodes)
  plus :meth:`~ResumableNavEnv.snapshot` / :meth:`~ResumableNavEnv.restore` of the whole simulator state
  (robot, crowd, clocks, every env's ``np.random.Generator``). Hand-written: torchrl has no notion of an
  env's internal state. After :meth:`restore` the next full ``reset()`` (the one a collector does when it
  starts) returns the restored state instead of starting new episodes, so a resumed run continues the
  episodes that were running when it stopped.
* collector: ``torchrl.collectors.Collector`` (one process, :func:`idc.algos.rl.rollout.batch_collector`;
  ``rl.collector=single``, the default) or
  ``MultiSyncCollector`` with 2 workers (``rl.collector=multisync``). ``bench/bench_rl.py`` measures both; on
  the 2-core box the single process pays (see the report in the docstring of that script). Resume is exact
  with the single-process collector only (worker env state is not checkpointed).
* update: :func:`idc.algos.rl.actor_critic.update` (the one update of the project, also the IRL loop's): A2C
  (``algo.name=a2c``) or clipped PPO (``ppo``), L_V = mean (G - V)^2 of §9, advantages from
  ``GAE(gamma, lmbda, vectorized=True)`` (time-outs are truncations: GAE bootstraps them, §9, Eq. 26),
  ``epochs`` x ``minibatches`` Adam steps per iteration (one Adam over actor and critic, ``lr``,
  ``weight_decay`` 1e-4, gradient-norm clip), optional per-minibatch advantage normalisation
  (``algo.normalize_advantage``; off for the paper's A2C, or L_pi loses its meaning for the criterion).
* convergence (§9): L̄_k = mean over the last ``convergence_window`` iterations of ½(|L_pi| + L_V) <
  ``convergence_threshold``; cap ``algo.max_iterations``.
* TAR (§9): the mean undiscounted return of ``algo.eval_episodes`` deterministic (mean-action) episodes with
  fixed seeds, every ``algo.eval_every`` iterations; completion, collision and time-out rates and the peak
  |acceleration| come from the same episodes (hand-written loop on :class:`NavSim`: a policy-only rollout).

* warm starts (labelled deviations, off by default): ``rl.init_policy`` loads actor and critic from a
  ``policy.pt`` with the same observation layout (a curriculum: e.g. no pedestrians first, then 15);
  ``rl.bc_teacher`` (with ``rl.bc_frames`` > 0) fits the actor to a scripted controller first (goal-PD or the
  social-force robot; :func:`idc.stages.rl_setup.pretrain_bc`). ``rl.keep_best`` saves the best evaluated iterate as policy.pt.
  ``rl.constant_social`` replaces the learned R_theta by a constant in [-1, 0] (a time cost) while no IRL
  reward has been trained; the real R_s is ``reward.social=true`` with ``outputs/irl/<scene>/reward.pt``.
* runtime: one torch thread and flush-to-zero denormals (:func:`setup_runtime`).

:class:`Trainer` owns all of it and receives its options as a :class:`TrainerParams`; it is built from the
config by :func:`idc.stages.rl_setup.make_trainer`. :meth:`Trainer.iterate` runs one iteration and returns its curve row;
:meth:`Trainer.checkpoint` / :meth:`Trainer.load_checkpoint` write and read everything a resume needs.
"""

from __future__ import annotations

import copy
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType

from idc.algos.rl import actor_critic as ac
from idc.algos.rl.actor_critic import NonFiniteLossError, UpdateParams
from idc.algos.rl.rollout import batch_collector
from idc.envs.nav_env import NavEnv
from idc.envs.task import Outcome
from idc.errors import IdcError
from idc.models import policy as pol

CHECKPOINT_KIND = "idc.rl_checkpoint"
CHECKPOINT_FORMAT = 1

__all__ = [
    "NonFiniteLossError",
    "ResumableNavEnv",
    "Trainer",
    "TrainerParams",
    "WorkerEnv",
    "converged",
    "evaluate",
    "make_collector",
    "read_checkpoint",
    "setup_runtime",
]


# ---------------------------------------------------------------------------------------------- runtime
def setup_runtime(threads: int = 1) -> None:
    """Flush denormals to zero (without it the MLP slows down ~3x over training, MODEL.md §14) and use one
    intra-op thread: the 128-wide MLP on batches of 60-500 rows ran 10x faster with 1 thread than with 2 on
    the 2-core box while the numpy env shares the cores (2.5 ms vs 0.24 ms per forward pass, measured)."""
    torch.set_flush_denormal(True)
    torch.set_num_threads(threads)


# ---------------------------------------------------------------------------------------------- env
_ARRAY_OWNERS = ("sim", "crowd")


class ResumableNavEnv(NavEnv):
    """:class:`NavEnv` whose complete simulator state can be saved and restored (see the module doc)."""

    def __init__(self, sim, device: str = "cpu"):
        super().__init__(sim, device)
        self._restored = False

    def _owners(self) -> dict:
        sims = getattr(self.sim, "sims", None)
        if sims is None:
            return {"sim": self.sim, "crowd": self.sim.crowd}
        owners = {}
        for k, sub in enumerate(sims):  # MultiSim (env.train_scenes): every scene's simulator and crowd
            owners[f"sim{k}"], owners[f"crowd{k}"] = sub, sub.crowd
        return owners

    def snapshot(self) -> dict:
        """Every numpy array (and list of arrays) of the sim and its crowd, copied, and every env generator's
        state. Scalars and parameters are fixed at construction and not saved."""
        arrays = {}
        for name, obj in self._owners().items():
            for k, v in vars(obj).items():
                if isinstance(v, np.ndarray):
                    arrays[f"{name}.{k}"] = torch.from_numpy(np.array(v, copy=True))
                elif isinstance(v, list) and v and all(isinstance(x, np.ndarray) for x in v):
                    for j, x in enumerate(v):  # per-env arrays of varying shape (e.g. crowd._avoid)
                        arrays[f"{name}.{k}#{j}"] = torch.from_numpy(np.array(x, copy=True))
        rngs = json.dumps([g.bit_generator.state for g in self.sim.rngs])
        return {"arrays": arrays, "rngs": rngs}

    def restore(self, snap: dict) -> None:
        owners = self._owners()
        for key, t in snap["arrays"].items():
            name, attr = key.split(".", 1)
            arr = t.numpy()
            if "#" in attr:
                attr, j = attr.split("#")
                lst = getattr(owners[name], attr, None)
                if not isinstance(lst, list) or int(j) >= len(lst):
                    raise IdcError(f"checkpoint env state '{key}' does not fit this env")
                lst[int(j)] = arr.copy()
                continue
            cur = getattr(owners[name], attr, None)
            if not isinstance(cur, np.ndarray) or cur.shape != arr.shape:
                raise IdcError(f"checkpoint env state '{key}' does not fit this env ({arr.shape})")
            cur[...] = arr
        states = json.loads(snap["rngs"])
        if len(states) != self.sim.B:
            raise IdcError(f"checkpoint holds {len(states)} env generators, this env has {self.sim.B}")
        for g, st in zip(self.sim.rngs, states):
            g.bit_generator.state = st
        self._restored = True

    def _reset(self, tensordict=None, **kwargs) -> TensorDict:
        partial = tensordict is not None and "_reset" in tensordict.keys()  # noqa: SIM118
        if self._restored and not partial:
            self._restored = False  # the collector's first full reset: hand back the restored state
            done = torch.from_numpy(self.sim.done.copy()).unsqueeze(-1)
            return TensorDict({
                "observation": self._t(self.sim.observe()),
                "log": self._log_t(self.sim.log(), self.sim.outcome),
                "terms": self._terms_t(None),
                "done": done, "terminated": done.clone(), "truncated": torch.zeros_like(done),
            }, batch_size=self.batch_size)
        return super()._reset(tensordict, **kwargs)


@dataclass(frozen=True)
class WorkerEnv:
    """Picklable env factory of one collector worker process (``rl.collector=multisync``): in the worker it
    sets the runtime of :func:`setup_runtime` (one intra-op thread, denormals flushed) and seeds the worker's
    global torch RNG, which draws its exploration noise, with ``torch_seed`` before ``make()`` builds the env.

    Without the seed every worker process starts from torch's fixed default seed (spawn / forkserver) or a
    copy of the parent's RNG (fork): reproducible, but the two workers then draw the same noise sequence."""

    make: object  # () -> ResumableNavEnv, picklable
    torch_seed: int

    def __call__(self) -> ResumableNavEnv:
        setup_runtime()
        torch.manual_seed(int(self.torch_seed))
        return self.make()


def make_collector(env: ResumableNavEnv, actor, frames_per_batch: int, kind: str = "single", worker_envs=()):
    """``kind`` (``rl.collector``): ``single`` -> :func:`idc.algos.rl.rollout.batch_collector` over ``env``;
    ``multisync`` -> ``MultiSyncCollector`` over the env factories ``worker_envs`` (one worker process each,
    picklable callables returning a :class:`ResumableNavEnv`)."""
    fpb = int(frames_per_batch)
    if kind == "single":
        if fpb % env.sim.B:
            raise IdcError(f"algo.frames_per_batch={fpb} is not a multiple of algo.num_envs={env.sim.B}")
        return batch_collector(env, actor, fpb)
    if kind == "multisync":
        from torchrl.collectors import MultiSyncCollector

        if not worker_envs:
            raise IdcError("rl.collector=multisync needs the worker env factories")
        return MultiSyncCollector(list(worker_envs), actor, frames_per_batch=fpb, total_frames=-1, cat_results=0,
                                  exploration_type=ExplorationType.RANDOM,
                                  auto_register_policy_transforms=False)
    raise IdcError(f"rl.collector must be 'single' or 'multisync', got {kind!r}")


def converged(curves: list[dict], window: int, threshold: float) -> bool:
    """§9: mean over the last ``window`` iterations of ½(|L_pi| + L_V) below ``threshold``."""
    if len(curves) < window:
        return False
    vals = [0.5 * (abs(r["loss_policy"]) + r["loss_value"]) for r in curves[-window:]]
    return float(np.mean(vals)) < threshold


# ---------------------------------------------------------------------------------------------- evaluation
def evaluate(sim, mean_fn, seeds) -> dict:
    """Run ``len(seeds)`` deterministic episodes (one per env of ``sim``, ``sim.B == len(seeds)``) to the end.

    ``mean_fn``: (B, obs_dim) float32 tensor -> (B, act_dim) actions. Returns the TAR (mean undiscounted
    return), completion / collision / time-out rates and the peak |acceleration| [m/s^2] over all steps."""
    n = len(seeds)
    sim.reset(np.arange(n), seeds=seeds)
    ret = np.zeros(n)
    peak = np.zeros(n)
    obs = sim.observe()
    with torch.inference_mode():
        while not sim.done.all():
            running = ~sim.done
            act = mean_fn(torch.as_tensor(obs, dtype=torch.float32)).numpy()
            out = sim.step(act)
            ret += out["reward"]
            acc = np.hypot(*out["log"]["acceleration"].T)
            peak = np.where(running, np.maximum(peak, acc), peak)
            obs = out["obs"]
    oc = sim.outcome
    return {"tar": float(ret.mean()), "eval_completion": float(np.mean(oc == Outcome.GOAL)),
            "eval_collision": float(np.mean(oc == Outcome.COLLISION)),
            "eval_timeout": float(np.mean(oc == Outcome.TIMEOUT)),
            "eval_peak_acc": float(peak.max())}


# ---------------------------------------------------------------------------------------------- trainer
@dataclass(frozen=True)
class TrainerParams:
    """What :class:`Trainer` needs besides its objects (built by :func:`idc.stages.algo_params.trainer_params`
    from ``algo.*`` and ``rl.*``)."""

    update: UpdateParams  # the actor-critic update (algo.name, epochs, minibatches, GAE, coefficients)
    frames_per_batch: int  # algo.frames_per_batch
    max_iterations: int  # algo.max_iterations
    eval_seeds: tuple[int, ...]  # one deterministic evaluation episode per seed
    eval_every: int = 1  # algo.eval_every
    critic_warmup: int = 0  # rl.critic_warmup: first iterations update the critic only
    collector: str = "single"  # rl.collector: single | multisync
    keep_best: bool = False  # rl.keep_best
    patience: int | None = None  # rl.patience (evaluations without a new best)
    target_completion: float | None = None  # rl.target_completion
    stop_at_convergence: bool = False  # algo.stop_at_convergence
    convergence_window: int = 10  # algo.convergence_window
    convergence_threshold: float = 0.0  # algo.convergence_threshold


@dataclass
class Trainer:
    """Everything one training run holds. Build with :func:`idc.stages.rl_setup.make_trainer`."""

    params: TrainerParams
    env: ResumableNavEnv
    eval_sim: object
    nets: pol.PolicyNets
    gae: object
    optim: torch.optim.Optimizer
    worker_envs: tuple = ()  # rl.collector=multisync: picklable env factories, one per worker process
    collector: object = None
    iteration: int = 0
    frames: int = 0
    curves: list = field(default_factory=list)
    converged_at: int | None = None
    bc_stats: dict | None = None
    best: dict | None = None  # rl.keep_best: {"iteration", "completion", "tar", "actor", "critic"} of the best eval
    _iter: object = None

    @property
    def mode(self) -> str:
        return self.env.sim.s.mode

    @property
    def layout(self):
        return self.env.sim.layout

    def settings(self) -> dict:
        s = self.env.sim.s
        return {k: getattr(s, k) for k in pol.SETTING_KEYS}

    def start_collector(self) -> None:
        if self.collector is None:
            p = self.params
            threads = torch.get_num_threads()
            self.collector = make_collector(self.env, self.nets.actor, p.frames_per_batch, p.collector,
                                            self.worker_envs)
            # MultiSyncCollector sets this process's intra-op threads to (threads - workers) when it starts and
            # to (threads + workers) when it shuts down: keep the count of setup_runtime, so that the update runs
            # with the same threads (same float reductions) whichever collector there is
            torch.set_num_threads(threads)
            self._iter = iter(self.collector)

    def close(self) -> None:
        if self.collector is not None:
            threads = torch.get_num_threads()
            self.collector.shutdown()
            torch.set_num_threads(threads)
            self.collector = None

    # ------------------------------------------------------------------------------------------ one step
    def iterate(self) -> dict:
        """Collect one batch, update, evaluate if due; append and return the curve row."""
        a = self.params
        self.start_collector()
        t0 = time.perf_counter()
        data = next(self._iter)
        t_collect = time.perf_counter() - t0
        n_frames = int(data.numel())
        names = self.env.sim.term_names
        terms = data.get(("next", "terms")).reshape(-1, len(names)).mean(0)
        done = data.get(("next", "done")).reshape(-1)
        outcome = data.get(("next", "log"))[..., -1].reshape(-1)[done]
        try:
            sums = ac.update(a.update, self.nets.actor, self.nets.critic, self.optim, self.gae, data,
                             critic_only=self.iteration < a.critic_warmup)
        except NonFiniteLossError as exc:
            raise NonFiniteLossError(f"iteration {self.iteration + 1}: {exc}") from None
        if a.collector != "single":
            self.collector.update_policy_weights_()
        t_update = time.perf_counter() - t0 - t_collect
        self.iteration += 1
        self.frames += n_frames
        row = {"iteration": self.iteration, "frames": self.frames,
               **sums,
               "log_std": float(pol.log_std(self.nets.actor).detach().mean())}
        row["episodes"] = int(outcome.numel())
        row["train_completion"] = float((outcome == Outcome.GOAL).float().mean()) if outcome.numel() else float("nan")
        row["train_collision"] = float((outcome == Outcome.COLLISION).float().mean()) if outcome.numel() else float("nan")
        row["reward_mean"] = float(data.get(("next", "reward")).mean())
        row.update({f"r_{k}": float(v) for k, v in zip(names, terms)})
        ev = {"tar": float("nan"), "eval_completion": float("nan"), "eval_collision": float("nan"),
              "eval_timeout": float("nan"), "eval_peak_acc": float("nan")}
        last = self.iteration >= a.max_iterations
        if self.iteration % max(1, a.eval_every) == 0 or last:
            ev = evaluate(self.eval_sim, pol.mean_net(self.nets.actor), list(a.eval_seeds))
        row.update(ev)
        if a.keep_best and math.isfinite(ev["tar"]):
            self._track_best(ev)
        wall = time.perf_counter() - t0
        row.update({"collect_fps": n_frames / max(t_collect, 1e-9), "train_fps": n_frames / max(
            t_collect + t_update, 1e-9), "fps": n_frames / max(wall, 1e-9), "wall_s": wall})
        self.curves.append(row)
        if self.converged_at is None and converged(self.curves, a.convergence_window, a.convergence_threshold):
            self.converged_at = self.iteration
        return row

    def evaluate_warm_start(self) -> dict:
        """Evaluate the warm-started policy before any RL update (iteration 0); with ``rl.keep_best`` it is
        the first candidate, so a run whose RL updates never beat its warm start says so (selected 0)."""
        ev = evaluate(self.eval_sim, pol.mean_net(self.nets.actor), list(self.params.eval_seeds))
        self.bc_stats = {**(self.bc_stats or {}), **{f"warm_{k}": v for k, v in ev.items()}}
        if self.params.keep_best:
            self._track_best(ev)
        return ev

    def _track_best(self, ev: dict) -> None:
        """Keep the weights of the evaluated iterate with the highest eval completion (ties: higher TAR)."""
        key = (ev["eval_completion"], ev["tar"])
        if self.best is None or key > (self.best["completion"], self.best["tar"]):
            self.best = {"iteration": self.iteration, "completion": ev["eval_completion"], "tar": ev["tar"],
                         "actor": {k: v.detach().clone() for k, v in self.nets.actor.state_dict().items()},
                         "critic": {k: v.detach().clone() for k, v in self.nets.critic.state_dict().items()}}

    def should_stop(self) -> str | None:
        """Why training ends now (``None``: go on)."""
        p = self.params
        if self.iteration >= p.max_iterations:
            return "iteration cap"
        if p.stop_at_convergence and self.converged_at is not None:
            return "converged"
        pat = p.patience
        if pat is not None and self.best is not None:
            evals_since = sum(1 for r in self.curves if r["iteration"] > self.best["iteration"]
                              and math.isfinite(float(r["tar"])))
            if evals_since >= pat:
                return "patience"
        tgt = p.target_completion
        if tgt is not None and self.curves and self.curves[-1]["eval_completion"] >= tgt:
            return "target completion"
        return None

    # ------------------------------------------------------------------------------------------ checkpoints
    def save_policy(self, path, config: dict | None = None, git_commit: str = "unknown",
                    which: str = "last") -> Path:
        """Write ``policy.pt``: the current weights (``which="last"``) or, with ``which="best"`` and a best
        iterate recorded (``rl.keep_best``), the weights of the best evaluated iterate."""
        extra = {"iteration": self.iteration, "frames": self.frames, "converged_at": self.converged_at}
        actor, critic = self.nets.actor, self.nets.critic
        if which == "best" and self.best is not None:
            actor, critic = copy.deepcopy(actor), copy.deepcopy(critic)
            actor.load_state_dict(self.best["actor"])
            critic.load_state_dict(self.best["critic"])
            extra.update({"selected": "best", "best_iteration": self.best["iteration"],
                          "best_eval_completion": self.best["completion"], "best_tar": self.best["tar"]})
        return pol.save_policy(path, actor, critic, layout=self.layout, mode=self.mode,
                               settings=self.settings(), config=config, optimizer=self.optim,
                               git_commit=git_commit, extra=extra)

    def checkpoint(self, path, extra: dict | None = None) -> Path:
        """Atomically write everything a resume needs (networks, optimiser, torch RNG, env state, curves);
        ``extra`` adds entries (the stage records the run's config there, for the resume check)."""
        from idc import checkpoint

        extra = dict(extra or {})
        run = extra.pop("config", None)
        state = {"optimizer": self.optim.state_dict(), "torch_rng": torch.get_rng_state(),
                 "env": self.env.snapshot(), "iteration": self.iteration, "frames": self.frames,
                 "converged_at": -1 if self.converged_at is None else self.converged_at,
                 "curves": json.dumps(self.curves), "best": self.best or {},
                 "bc_stats": json.dumps(self.bc_stats or {}), **extra}
        return checkpoint.save(path, "trainer", meta={"layout": self.layout.to_dict(), "mode": self.mode},
                               tensors={"actor": self.nets.actor.state_dict(),
                                        "critic": self.nets.critic.state_dict()},
                               state=state, config={} if run is None else {"run": run})

    def load_checkpoint(self, path) -> None:
        """Restore a :meth:`checkpoint` (must be called before the collector starts)."""
        from idc import checkpoint

        path = Path(path)
        p = read_checkpoint(path)
        try:
            self.layout.check_compatible(p["layout"])
        except ValueError as exc:
            raise checkpoint.MismatchError(f"{path}: {exc}") from None
        if p["mode"] != self.mode:
            raise checkpoint.MismatchError(f"{path}: trained in mode {p['mode']!r}, this config is {self.mode!r}")
        if self.collector is not None:
            raise RuntimeError("load_checkpoint must precede the first iteration")
        try:
            self.nets.actor.load_state_dict(p["actor"])
            self.nets.critic.load_state_dict(p["critic"])
            self.optim.load_state_dict(p["optimizer"])
        except (RuntimeError, ValueError, KeyError) as exc:
            raise checkpoint.MismatchError(f"{path}: networks do not fit this config "
                                           f"({checkpoint.first_line(exc)})") from None
        self.env.restore(p["env"])
        torch.set_rng_state(p["torch_rng"])
        self.iteration = int(p["iteration"])
        self.frames = int(p["frames"])
        self.converged_at = None if int(p["converged_at"]) < 0 else int(p["converged_at"])
        self.curves = json.loads(p["curves"])
        self.best = dict(p["best"]) if p.get("best") else None
        self.bc_stats = json.loads(p.get("bc_stats") or "{}") or None


def describe_file(payload) -> str:
    """What a loaded ``.pt`` payload is, in words (for wrong-kind messages; :func:`idc.checkpoint.describe`)."""
    from idc import checkpoint

    return checkpoint.describe(payload)


def read_checkpoint(path) -> dict:
    """The fields of a training checkpoint (:meth:`Trainer.checkpoint`, either :mod:`idc.checkpoint` version) as
    one flat dict (``actor``, ``critic``, ``layout``, ``mode``, ``optimizer``, ``env``, ..., and ``config``, the
    run's config as JSON, when recorded). A missing or unreadable file, or one of another kind or version, is a
    one-line :class:`idc.checkpoint.CheckpointError` saying what the file is."""
    from idc import checkpoint

    path = Path(path)
    try:
        c = checkpoint.load(path, "trainer")
    except checkpoint.MissingCheckpointError:
        raise checkpoint.MissingCheckpointError(f"{path}: no training checkpoint to resume from") from None
    except checkpoint.WrongKindError as exc:
        raise checkpoint.WrongKindError(f"{exc}; resume reads the run's checkpoint.pt") from None
    need = [k for k in ("layout", "mode") if k not in c.meta] + [k for k in ("actor", "critic") if k not in
                                                                 c.tensors]
    need += [k for k in ("optimizer", "torch_rng", "env", "iteration", "frames", "converged_at", "curves")
             if k not in c.state]
    if need:
        raise checkpoint.CorruptCheckpointError(f"{path}: training checkpoint lacks {need}")
    return {**c.state, **c.meta, **c.tensors, **({"config": c.config["run"]} if "run" in c.config else {})}

