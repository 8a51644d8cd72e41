"""A2C / PPO training of the navigation policy on torchrl (MODEL.md §9), with exact resume.

Pieces (all torchrl / tensordict unless noted):

* env: :class:`ResumableNavEnv`, the batched :class:`idc.envs.nav_env.NavEnv` (``algo.num_envs`` episodes)
  plus :meth:`~ResumableNavEnv.snapshot` / :meth:`~ResumableNavEnv.restore` of the whole simulator state
  (robot, crowd, clocks, every env's ``np.random.Generator``). Hand-written: torchrl has no notion of an
  env's internal state. After :meth:`restore` the next full ``reset()`` (the one a collector does when it
  starts) returns the restored state instead of starting new episodes, so a resumed run continues the
  episodes that were running when it stopped.
* collector: ``torchrl.collectors.Collector`` (one process; ``rl.collector=single``, the default) or
  ``MultiSyncCollector`` with 2 workers (``rl.collector=multisync``). ``bench/bench_rl.py`` measures both; on
  the 2-core box the single process pays (see the report in the docstring of that script). Resume is exact
  with the single-process collector only (worker env state is not checkpointed).
* losses: ``A2CLoss`` (``algo.name=a2c``) or ``ClipPPOLoss`` (``ppo``), ``loss_critic_type="l2"`` so that the
  logged critic loss is L_V = mean (G - V)^2 of §9; advantages from ``GAE(gamma, lmbda, vectorized=True)``.
  Time-outs are truncations: GAE bootstraps them (§9, Eq. 26).
* optimiser: one Adam over actor and critic, ``lr``, ``weight_decay`` 1e-4, gradient-norm clip, ``epochs`` x
  ``minibatches`` steps per iteration; optional per-minibatch advantage normalisation
  (``algo.normalize_advantage``; off for the paper's A2C, or L_pi loses its meaning for the criterion).
* convergence (§9): L̄_k = mean over the last ``convergence_window`` iterations of ½(|L_pi| + L_V) <
  ``convergence_threshold``; cap ``algo.max_iterations``.
* TAR (§9): the mean undiscounted return of ``algo.eval_episodes`` deterministic (mean-action) episodes with
  fixed seeds, every ``algo.eval_every`` iterations; completion, collision and time-out rates and the peak
  |acceleration| come from the same episodes (hand-written loop on :class:`NavSim`: a policy-only rollout).

* warm starts (labelled deviations, off by default): ``rl.init_policy`` loads actor and critic from a
  ``policy.pt`` with the same observation layout (a curriculum: e.g. no pedestrians first, then 15);
  ``rl.bc_teacher`` (with ``rl.bc_frames`` > 0) fits the actor to a scripted controller first (goal-PD or the
  social-force robot; :func:`pretrain_bc`). ``rl.keep_best`` saves the best evaluated iterate as policy.pt.
  ``rl.constant_social`` replaces the learned R_theta by a constant in [-1, 0] (a time cost) while no IRL
  reward has been trained; the real R_s is ``reward.social=true`` with ``outputs/irl/<scene>/reward.pt``.
* runtime: one torch thread and flush-to-zero denormals (:func:`setup_runtime`).

:class:`Trainer` owns all of it; :meth:`Trainer.iterate` runs one iteration and returns its curve row;
:meth:`Trainer.checkpoint` / :meth:`Trainer.load_checkpoint` write and read everything a resume needs.
"""

from __future__ import annotations

import copy
import functools
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType

from idc.envs.nav_env import NavEnv
from idc.envs.task import Outcome
from idc.errors import IdcError
from idc.io import atomic_path
from idc.models import policy as pol
from idc.params import make_sim

CHECKPOINT_KIND = "idc.rl_checkpoint"
CHECKPOINT_FORMAT = 1


class NonFiniteLossError(IdcError):
    """A loss or gradient became NaN/inf; the run stops and the last good checkpoint is kept."""


class SocialRewardMissing(IdcError):
    """``reward.social=true`` but no learned reward checkpoint exists."""


# ---------------------------------------------------------------------------------------------- runtime
def setup_runtime(threads: int = 1) -> None:
    """Flush denormals to zero (without it the MLP slows down ~3x over training, MODEL.md §14) and use one
    intra-op thread: the 128-wide MLP on batches of 60-500 rows ran 10x faster with 1 thread than with 2 on
    the 2-core box while the numpy env shares the cores (2.5 ms vs 0.24 ms per forward pass, measured)."""
    torch.set_flush_denormal(True)
    torch.set_num_threads(threads)


# ---------------------------------------------------------------------------------------------- social reward
def social_path(cfg) -> Path:
    """``reward.social_path`` or ``<paths.outputs>/irl/<scene>/reward.pt`` (or its shipped copy under
    ``paths.models`` when that does not exist, :mod:`idc.shipped`)."""
    if cfg.reward.social_path:
        return Path(cfg.reward.social_path)
    from idc import shipped

    return shipped.fallback(cfg, Path(cfg.paths.outputs) / "irl" / cfg.scene.name / "reward.pt", "reward")


def make_social_fn(cfg):
    """The R_theta callable NavSim adds as the social term (§7.6): normalised social features (B, 24) ->
    (B,) in [-1, 0]; ``None`` when ``reward.social=false``. A missing file is a :class:`SocialRewardMissing`;
    a file of the wrong kind or layout is the reward module's ``CheckpointError``."""
    if not cfg.reward.social:
        return None
    if cfg.rl.constant_social is not None:
        # LABELLED STAND-IN, not the paper: R_theta == constant in [-1, 0], i.e. the time cost that R_s is in
        # §7.6, for training before the IRL stage has produced outputs/irl/<scene>/reward.pt
        value = float(cfg.rl.constant_social)
        if not -1.0 <= value <= 0.0:
            raise IdcError(f"rl.constant_social must lie in [-1, 0] like R_theta, got {value}")
        return lambda feats: np.full(len(feats), value)
    from idc.envs.observation import SOCIAL_MEMORY_LAYOUT, reward_layout_named
    from idc.models.reward_net import CheckpointError, load_reward

    path = social_path(cfg)
    if not path.is_file():
        raise SocialRewardMissing(
            f"{path}: no learned social reward; run `idc irl train` first, set reward.social_path, "
            "or train without R_s (reward.social=false)")
    from idc import io

    io.verify_unit(path.parent, need=[path.name])  # not a reward beside another run's files
    net = load_reward(path)
    try:  # σ (24 columns) or σ with memory (26; the env's social term then appends the previous velocity)
        layout = reward_layout_named(net.layout_version, net.feature_names)
    except ValueError as exc:
        raise CheckpointError(f"{path}: {exc}") from None
    net.eval()

    def social_fn(feats: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return net(torch.as_tensor(feats, dtype=torch.float32)).double().numpy()

    social_fn.memory = layout is SOCIAL_MEMORY_LAYOUT
    return social_fn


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


def scene_cfg(cfg, name: str, scenes=None):
    """``cfg`` with the scene section ``name``: its own when it is that scene, else ``scenes[name]`` (the
    sections the stage composed, :func:`idc.stages.sections.train_scenes`)."""
    import dataclasses

    if cfg.scene.name == name:
        return cfg
    if not scenes or name not in scenes:
        raise IdcError(f"env.train_scenes: no scene section '{name}' was passed in (the stage composes them: "
                       f"idc.stages.sections.train_scenes(cfg))")
    return dataclasses.replace(cfg, scene=scenes[name])


def make_batch_sim(cfg, batch_size: int, social_fn=None, seed: int = 0, scenes=None):
    """A NavSim of ``batch_size`` envs, or with ``env.train_scenes`` a :class:`idc.envs.multi.MultiSim` whose
    envs are split evenly over those scenes (labelled deviation: training in scene 1 and scene 2 at once);
    ``scenes`` {name: SceneConfig} holds their sections (:func:`idc.stages.sections.train_scenes`)."""
    names = cfg.env.train_scenes
    if not names:
        return make_sim(cfg, batch_size=batch_size, social_fn=social_fn, seed=seed)
    from idc.envs.multi import MultiSim, split_batch

    try:
        sizes = split_batch(batch_size, len(names))
    except ValueError as exc:
        raise IdcError(f"env.train_scenes={list(names)}: {exc}") from None
    return MultiSim([make_sim(scene_cfg(cfg, name, scenes), batch_size=b, social_fn=social_fn,
                              seed=seed + 100_003 * k)
                     for k, (name, b) in enumerate(zip(names, sizes))])


def make_train_env(cfg, social_fn=None, seed: int | None = None, batch_size: int | None = None,
                   scenes=None) -> ResumableNavEnv:
    """``algo.num_envs`` training episodes (or ``batch_size``) seeded from ``cfg.seed`` (or ``seed``)."""
    sim = make_batch_sim(cfg, batch_size or cfg.algo.num_envs, social_fn=social_fn,
                         seed=cfg.seed if seed is None else seed, scenes=scenes)
    return ResumableNavEnv(sim)


def _worker_env(cfg, worker: int, scenes=None):
    """Env factory for a collector worker (top level so that it pickles)."""
    B = max(1, cfg.algo.num_envs // 2)
    return ResumableNavEnv(make_batch_sim(cfg, B, social_fn=make_social_fn(cfg), seed=cfg.seed * 1000 + 17 + worker,
                                          scenes=scenes))


def make_collector(cfg, env: ResumableNavEnv, actor, kind: str | None = None, scenes=None):
    """``rl.collector``: ``single`` -> ``Collector(env, actor)``; ``multisync`` -> ``MultiSyncCollector`` with
    2 worker processes of ``num_envs // 2`` envs each. ``frames_per_batch`` from ``algo``."""
    kind = kind or cfg.rl.collector
    fpb = cfg.algo.frames_per_batch
    if kind == "single":
        from torchrl.collectors import Collector

        if fpb % env.sim.B:
            raise IdcError(f"algo.frames_per_batch={fpb} is not a multiple of algo.num_envs={env.sim.B}")
        return Collector(env, actor, frames_per_batch=fpb, total_frames=-1,
                         exploration_type=ExplorationType.RANDOM, auto_register_policy_transforms=False)
    if kind == "multisync":
        from torchrl.collectors import MultiSyncCollector

        B = max(1, cfg.algo.num_envs // 2)
        if fpb % (2 * B):
            raise IdcError(f"algo.frames_per_batch={fpb} is not a multiple of 2 x {B} worker envs")
        return MultiSyncCollector([functools.partial(_worker_env, cfg, w, scenes) for w in range(2)], actor,
                                  frames_per_batch=fpb, total_frames=-1, cat_results=0,
                                  exploration_type=ExplorationType.RANDOM,
                                  auto_register_policy_transforms=False)
    raise IdcError(f"rl.collector must be 'single' or 'multisync', got {kind!r}")


# ---------------------------------------------------------------------------------------------- losses
def make_loss(cfg, actor, critic):
    """``A2CLoss`` or ``ClipPPOLoss`` with an l2 critic loss and entropy logged (coefficient ``entropy_coef``)."""
    from torchrl.objectives import A2CLoss, ClipPPOLoss

    common = {"entropy_bonus": True, "entropy_coeff": cfg.algo.entropy_coef, "critic_coeff": 1.0,
                  "loss_critic_type": "l2"}
    if cfg.algo.name.value == "ppo":
        return ClipPPOLoss(actor, critic, clip_epsilon=cfg.algo.clip_epsilon, normalize_advantage=False, **common)
    return A2CLoss(actor, critic, **common)


def make_gae(cfg, critic):
    from torchrl.objectives.value import GAE

    return GAE(gamma=cfg.algo.gamma, lmbda=cfg.algo.lmbda, value_network=critic, vectorized=True)


def gaussian_entropy(actor) -> float:
    """Entropy [nats] of the diagonal Gaussian policy: sum(log sigma) + d/2 (1 + log 2 pi) (state-independent;
    torchrl's losses only report entropy when its coefficient is non-zero)."""
    ls = pol.log_std(actor).detach()
    return float(ls.sum() + 0.5 * ls.numel() * (1.0 + math.log(2 * math.pi)))


def update(loss, gae, optim, data, algo, actor, critic_only: bool = False) -> dict:
    """One iteration's optimisation on a collected batch ``data`` (B, T): ``algo.epochs`` passes, each
    recomputing GAE and taking ``algo.minibatches`` Adam steps on a random split of the B*T frames (gradient
    norm clipped to ``algo.grad_clip``); ``critic_only`` drops the policy and entropy terms (critic warm-up
    after a warm start, ``rl.critic_warmup``). Returns the means over steps of ``loss_policy`` (L_pi),
    ``loss_value`` (L_V), ``entropy`` and ``grad_norm``. Raises :class:`NonFiniteLossError` on NaN/inf."""
    sums = {"loss_policy": 0.0, "loss_value": 0.0, "entropy": 0.0, "grad_norm": 0.0}
    n_steps = 0
    for _ in range(algo.epochs):
        with torch.no_grad():
            gae(data)
        flat = data.reshape(-1)
        perm = torch.randperm(flat.numel())
        for chunk in perm.chunk(algo.minibatches):
            mb = flat[chunk]
            if algo.normalize_advantage:
                adv = mb.get("advantage")
                mb.set("advantage", (adv - adv.mean()) / (adv.std() + 1e-8))
            out = loss(mb)
            total = (out["loss_critic"] if critic_only else
                     out["loss_objective"] + out["loss_critic"] + out.get("loss_entropy", 0.0))
            if not torch.isfinite(total):
                raise NonFiniteLossError(
                    f"non-finite loss (policy {float(out['loss_objective'].detach()):.4g}, value "
                    f"{float(out['loss_critic'].detach()):.4g}); the run stops, the last good checkpoint is kept")
            optim.zero_grad(set_to_none=True)
            total.backward()
            gn = torch.nn.utils.clip_grad_norm_(loss.parameters(), algo.grad_clip)
            if not torch.isfinite(gn):
                raise NonFiniteLossError("non-finite gradient; the run stops, the last good checkpoint is kept")
            optim.step()
            sums["loss_policy"] += float(out["loss_objective"].detach())
            sums["loss_value"] += float(out["loss_critic"].detach())
            sums["entropy"] += gaussian_entropy(actor)
            sums["grad_norm"] += float(gn)
            n_steps += 1
    return {k: v / n_steps for k, v in sums.items()}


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


def eval_seeds(cfg) -> list[int]:
    return [cfg.rl.eval_seed * 1000 + j for j in range(cfg.algo.eval_episodes)]


# ---------------------------------------------------------------------------------------------- trainer
@dataclass
class Trainer:
    """Everything one training run holds. Build with :func:`make_trainer`."""

    cfg: object
    env: ResumableNavEnv
    eval_sim: object
    nets: pol.PolicyNets
    loss: object
    gae: object
    optim: torch.optim.Optimizer
    collector: object = None
    iteration: int = 0
    frames: int = 0
    curves: list = field(default_factory=list)
    converged_at: int | None = None
    bc_stats: dict | None = None
    best: dict | None = None  # rl.keep_best: {"iteration", "completion", "tar", "actor", "critic"} of the best eval
    scenes: dict | None = None  # the env.train_scenes sections {name: SceneConfig} (idc.stages.sections)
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
            self.collector = make_collector(self.cfg, self.env, self.nets.actor, scenes=self.scenes)
            self._iter = iter(self.collector)

    def close(self) -> None:
        if self.collector is not None:
            self.collector.shutdown()
            self.collector = None

    # ------------------------------------------------------------------------------------------ one step
    def iterate(self) -> dict:
        """Collect one batch, update, evaluate if due; append and return the curve row."""
        a = self.cfg.algo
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
            sums = update(self.loss, self.gae, self.optim, data, a, self.nets.actor,
                          critic_only=self.iteration < self.cfg.rl.critic_warmup)
        except NonFiniteLossError as exc:
            raise NonFiniteLossError(f"iteration {self.iteration + 1}: {exc}") from None
        if self.cfg.rl.collector != "single":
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
        if self.iteration % max(1, self.cfg.algo.eval_every) == 0 or last:
            ev = evaluate(self.eval_sim, pol.mean_net(self.nets.actor), eval_seeds(self.cfg))
        row.update(ev)
        if self.cfg.rl.keep_best and math.isfinite(ev["tar"]):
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
        ev = evaluate(self.eval_sim, pol.mean_net(self.nets.actor), eval_seeds(self.cfg))
        self.bc_stats = {**(self.bc_stats or {}), **{f"warm_{k}": v for k, v in ev.items()}}
        if self.cfg.rl.keep_best:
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
        if self.iteration >= self.cfg.algo.max_iterations:
            return "iteration cap"
        if self.cfg.algo.stop_at_convergence and self.converged_at is not None:
            return "converged"
        pat = self.cfg.rl.patience
        if pat is not None and self.best is not None:
            evals_since = sum(1 for r in self.curves if r["iteration"] > self.best["iteration"]
                              and math.isfinite(float(r["tar"])))
            if evals_since >= pat:
                return "patience"
        tgt = self.cfg.rl.target_completion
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
        payload = {
            "kind": CHECKPOINT_KIND, "format": CHECKPOINT_FORMAT,
            "actor": self.nets.actor.state_dict(), "critic": self.nets.critic.state_dict(),
            "optimizer": self.optim.state_dict(), "torch_rng": torch.get_rng_state(),
            "env": self.env.snapshot(), "iteration": self.iteration, "frames": self.frames,
            "converged_at": -1 if self.converged_at is None else self.converged_at,
            "curves": json.dumps(self.curves), "layout": self.layout.to_dict(), "mode": self.mode,
            "best": self.best or {}, "bc_stats": json.dumps(self.bc_stats or {}), **(extra or {}),
        }
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            torch.save(payload, fh)
            fh.flush()
            os.fsync(fh.fileno())
        return Path(path)

    def load_checkpoint(self, path) -> None:
        """Restore a :meth:`checkpoint` (must be called before the collector starts)."""
        path = Path(path)
        p = read_checkpoint(path)
        try:
            self.layout.check_compatible(p["layout"])
        except ValueError as exc:
            raise pol.CheckpointError(f"{path}: {exc}") from None
        if p["mode"] != self.mode:
            raise pol.CheckpointError(f"{path}: trained in mode {p['mode']!r}, this config is {self.mode!r}")
        if self.collector is not None:
            raise RuntimeError("load_checkpoint must precede the first iteration")
        try:
            self.nets.actor.load_state_dict(p["actor"])
            self.nets.critic.load_state_dict(p["critic"])
            self.optim.load_state_dict(p["optimizer"])
        except (RuntimeError, ValueError, KeyError) as exc:
            raise pol.CheckpointError(f"{path}: networks do not fit this config ({exc!s:.200})") from exc
        self.env.restore(p["env"])
        torch.set_rng_state(p["torch_rng"])
        self.iteration = int(p["iteration"])
        self.frames = int(p["frames"])
        self.converged_at = None if int(p["converged_at"]) < 0 else int(p["converged_at"])
        self.curves = json.loads(p["curves"])
        self.best = dict(p["best"]) if p.get("best") else None
        self.bc_stats = json.loads(p.get("bc_stats") or "{}") or None


_KINDS = {
    "idc.policy": "a policy file (policy.pt or last.pt of `idc rl train`)",
    "idc.reward_net": "a reward file (reward.pt of `idc irl train`)",
    "idc.irl_checkpoint": "an IRL resume checkpoint (outputs/irl/<scene>/checkpoint.pt of `idc irl train`)",
}


def describe_file(payload) -> str:
    """What a loaded ``.pt`` payload is, in words (for wrong-kind messages)."""
    if not isinstance(payload, dict):
        return f"a pickled {type(payload).__name__}, not an idc file"
    kind = payload.get("kind")
    if kind == CHECKPOINT_KIND:
        return f"an RL training checkpoint of format {payload.get('format')!r}"
    if kind in _KINDS:
        return _KINDS[kind]
    return f"a file of kind {kind!r}" if kind is not None else "a dict without an idc 'kind' entry"


def read_checkpoint(path) -> dict:
    """The payload of a training checkpoint (:meth:`Trainer.checkpoint`); a missing or unreadable file, or a
    file of another kind or format, is a one-line ``CheckpointError`` saying what the file is."""
    path = Path(path)
    if not path.is_file():
        raise pol.CheckpointError(f"{path}: no training checkpoint to resume from")
    try:
        p = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise pol.CheckpointError(f"{path}: corrupt or unreadable training checkpoint ({exc!s:.200})") from exc
    if not isinstance(p, dict) or p.get("kind") != CHECKPOINT_KIND or p.get("format") != CHECKPOINT_FORMAT:
        raise pol.CheckpointError(
            f"{path}: this is {describe_file(p)}, not an idc training checkpoint (kind {CHECKPOINT_KIND!r}, "
            f"format {CHECKPOINT_FORMAT}); resume reads the run's checkpoint.pt")
    return p


def imitates(cfg) -> bool:
    """Whether training starts with the imitation warm start (:func:`pretrain_bc`): a teacher, a budget, and
    no ``rl.init_policy`` (a given policy is the warm start then)."""
    return bool(cfg.rl.bc_teacher) and cfg.rl.bc_frames > 0 and not cfg.rl.init_policy


def bc_teacher(cfg):
    """The scripted controller ``rl.bc_teacher`` as ``sim -> actions``: ``goal_pd`` (the goal-PD controller of
    :mod:`idc.envs.controllers`, ``sim.kp``/``sim.kv``/``sim.v_pref``) or ``social_force`` (the social-force
    robot of :mod:`idc.envs.sf_robot` with ``rl.bc_teacher_params`` and v0 = ``sim.v_pref``)."""
    from idc.envs import controllers, sf_robot

    name = cfg.rl.bc_teacher
    if name == "goal_pd":
        rng = np.random.default_rng([cfg.seed, 7919])
        return lambda sim: controllers.scripted(sim, "goal_pd", cfg.sim.kp, cfg.sim.kv, cfg.sim.v_pref, rng)
    if name == "social_force":
        try:
            p = sf_robot.params_from_dict({"v0": cfg.sim.v_pref, **dict(cfg.rl.bc_teacher_params)})
        except KeyError as exc:
            raise IdcError(f"rl.bc_teacher_params: {exc.args[0]}") from None
        return lambda sim: (sf_robot.torque_increments(p, sim) if sim.s.mode == "idc"
                            else sf_robot.velocity_commands(p, sim))
    raise IdcError(f"rl.bc_teacher must be 'goal_pd' or 'social_force', got {name!r}")


def pretrain_bc(cfg, nets: pol.PolicyNets, social_fn=None, progress=None, scenes=None) -> dict:
    """LABELLED DEVIATION (a curriculum hook, not in the paper): imitation of a scripted controller
    (:func:`bc_teacher`, ``rl.bc_teacher``) as a warm start, by DAgger (Ross, Gordon & Bagnell 2011).

    Round 0 rolls out the teacher for ``rl.bc_frames`` decisions in ``algo.num_envs`` envs of the training
    scene and crowd (episodes restart when they end; env seed ``cfg.seed + 7919``); each later round
    (``rl.bc_rounds`` in all) rolls out the current student's mean action for as many decisions and labels
    every visited state with the teacher's action, so the student learns to recover from its own mistakes
    (plain behaviour cloning drifts off the teacher's states: measured, see docs/DEVIATIONS.md). After each
    round the actor mean tanh(MLP(s)) is fitted to all labels so far (MSE) and the critic to the discounted
    returns of the rollouts (gamma = ``algo.gamma``; unfinished tails bootstrapped with 0), ``rl.bc_epochs``
    passes of Adam (lr 1e-3) over minibatches of 512 (the loop is :func:`idc.algos.dagger.dagger`, shared with
    the IRL learner's warm start). With ``rl.bc_launch_time`` > 0 the states of each episode's first
    ``rl.bc_launch_time`` seconds (the launch from rest) weigh ``rl.bc_launch_weight`` times as much in the
    actor's loss. Returns the final losses and per-round completion."""
    from idc.algos.dagger import dagger

    lt, lw = float(cfg.rl.bc_launch_time), float(cfg.rl.bc_launch_weight)  # checked by idc.config._validate
    weight = None
    if lt > 0 and lw != 1.0:
        def weight(s):
            return np.where(np.asarray(s.t) < lt, lw, 1.0)
    teacher = bc_teacher(cfg)
    B = cfg.algo.num_envs
    sim = make_batch_sim(cfg, B, social_fn=social_fn, seed=cfg.seed + 7919, scenes=scenes)
    split = getattr(sim, "split_apply", None)  # a MultiSim labels each scene's envs with that scene's sim
    sim.reset()
    res = dagger([sim], pol.mean_net(nets.actor), nets.critic.module,
                 (lambda s: split(teacher)) if split is not None else teacher,
                 rounds=cfg.rl.bc_rounds, steps=cfg.rl.bc_frames // B, epochs=cfg.rl.bc_epochs, lr=1e-3,
                 gamma=cfg.algo.gamma, generator=torch.Generator().manual_seed(cfg.seed), progress=progress,
                 weight=weight)
    n = max(1, cfg.rl.bc_rounds)
    return {"bc_action_mse": res["action_mse"], "bc_value_mse": res["value_mse"], "bc_frames": int(res["frames"]),
            "bc_pd_completion": res["success_0"], "bc_rounds": n,
            "bc_student_completion": res[f"success_{n - 1}"] if n > 1 else float("nan")}


def make_trainer(cfg, social_fn=None, bc_progress=None, warm_start: bool = True, scenes=None) -> Trainer:
    """Build env, eval sim, networks (seeded by ``cfg.seed``), loss, GAE and Adam from the config
    (``scenes``: the sections of ``env.train_scenes``, :func:`idc.stages.sections.train_scenes`).

    The global torch RNG is seeded with ``cfg.seed`` (exploration noise and minibatch order draw from it)."""
    setup_runtime()
    torch.manual_seed(cfg.seed)
    env = make_train_env(cfg, social_fn, scenes=scenes)
    ecfg = cfg
    if cfg.rl.eval_task is not None:
        import dataclasses

        from idc.config import TaskMode

        try:
            ecfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, task=TaskMode(cfg.rl.eval_task)))
        except ValueError:
            raise IdcError(f"rl.eval_task must be null, 'fixed' or 'random', got {cfg.rl.eval_task!r}") from None
    eval_sim = make_batch_sim(ecfg, max(1, cfg.algo.eval_episodes), social_fn=social_fn, seed=cfg.rl.eval_seed,
                              scenes=scenes)
    nets = pol.make_policy(cfg, env.sim.obs_dim, env.sim.act_dim, seed=cfg.seed)
    if cfg.rl.init_policy:  # curriculum / fine-tuning: start from a trained policy with the same layout
        from idc import io

        io.verify_unit(Path(cfg.rl.init_policy).parent, need=[Path(cfg.rl.init_policy).name])
        warm = pol.load_policy(cfg.rl.init_policy, expected_layout=env.sim.layout)
        if warm.mode != env.sim.s.mode:
            raise pol.CheckpointError(f"{cfg.rl.init_policy}: trained in mode {warm.mode!r}, this config is "
                                      f"{env.sim.s.mode!r}")
        try:
            nets.actor.load_state_dict(warm.actor.state_dict())
            nets.critic.load_state_dict(warm.critic.state_dict())
        except RuntimeError as exc:
            raise pol.CheckpointError(f"{cfg.rl.init_policy}: networks do not fit algo.hidden ({exc!s:.150})") from None
    bc = None
    if warm_start and imitates(cfg):
        bc = pretrain_bc(cfg, nets, social_fn, progress=bc_progress, scenes=scenes)
    loss = make_loss(cfg, nets.actor, nets.critic)
    gae = make_gae(cfg, nets.critic)
    optim = torch.optim.Adam(loss.parameters(), lr=cfg.algo.lr, weight_decay=cfg.algo.weight_decay)
    if cfg.algo.minibatches < 1 or cfg.algo.epochs < 1:
        raise IdcError("algo.minibatches and algo.epochs must be >= 1")
    return Trainer(cfg, env, eval_sim, nets, loss, gae, optim, bc_stats=bc, scenes=scenes)
