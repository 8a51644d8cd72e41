"""The actor and critic of MODEL.md §9 and the policy checkpoint format.

Actor (torchrl ``ProbabilisticActor``)::

    observation (B, obs_dim) -> MLP obs_dim->128->128->128->act_dim (ReLU) -> tanh -> loc (B, act_dim)
                             -> state-independent learnable log sigma (act_dim,), init log 0.3 -> scale
    action ~ IndependentNormal(loc, scale)

Which distribution, and why: a plain **Normal** (torchrl ``IndependentNormal``, i.e. a diagonal Gaussian whose
log-prob sums over the action axis), *not* ``TanhNormal``. MODEL.md §9 specifies a tanh-squashed *mean* with
Gaussian noise, the executed action ``clip(a, -1, 1)`` and log-probabilities of the unclipped sample. The
clipping happens in the simulator (:meth:`idc.envs.nav_core.NavSim.step` clips every action), so the sample
stored by the collector, and scored by the losses, is the unclipped one. ``TanhNormal`` would squash the
samples instead; its log-prob needs ``atanh`` of stored actions, which is ill-conditioned at the bounds where
torque policies spend much of their time, and its mode is not ``tanh(mu)``.

The deterministic action (evaluation, TAR) is the mean ``tanh(MLP(s))``, already inside [-1, 1].

Critic (torchrl ``ValueOperator``): MLP obs_dim->128->128->128->1, ReLU, writing ``state_value`` (B, 1).

Checkpoint (:func:`save_policy` / :func:`load_policy`): an :mod:`idc.checkpoint` of kind ``policy`` (read with
``torch.load(weights_only=True)``): tensors ``actor`` and ``critic`` (state dicts); meta ``obs_dim``, ``act_dim``,
``hidden``, the observation layout (:meth:`idc.envs.observation.FeatureLayout.to_dict`), the action mode ("idc" |
"adm") and the env settings the policy was trained with (``yaw_mode``, ``decision_steps``, ``increment_scale``,
``control_dt``, ``adm_decision_dt``, ``guidance``); state: the optimizer state (for resume) and ``extra``; the
config keys that determine the policy. Any problem with a file (missing, unreadable, of another kind, another
layout) raises an :class:`idc.checkpoint.CheckpointError` (one line, naming the file).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict.nn import AddStateIndependentNormalScale, TensorDictModule
from torch import nn
from torchrl.modules import IndependentNormal, ProbabilisticActor, ValueOperator

from idc import checkpoint as ckpt
from idc.checkpoint import CheckpointError

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_KIND",
    "CheckpointError",
    "LoadedPolicy",
    "PolicyNets",
    "load_policy",
    "make_actor",
    "make_critic",
    "make_policy",
    "save_policy",
]

CHECKPOINT_KIND = "policy"  # the idc.checkpoint kind
CHECKPOINT_FORMAT = ckpt.VERSION
SETTING_KEYS = ("yaw_mode", "decision_steps", "increment_scale", "control_dt", "adm_decision_dt", "guidance")
#: settings a file may lack (written by an older idc), with the value that reproduces its behaviour
OPTIONAL_SETTINGS = {"increment_scale": None}
DEFAULT_HIDDEN: tuple[int, ...] = (128, 128, 128)
DEFAULT_INIT_LOG_STD = math.log(0.3)


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int) -> nn.Sequential:
    """ReLU MLP ``in_dim -> hidden... -> out_dim`` (linear output)."""
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        layers += [nn.Linear(d, int(h)), nn.ReLU()]
        d = int(h)
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


class MeanNet(nn.Module):
    """``tanh(MLP(s))``: the policy mean in [-1, 1]^act_dim, (B, obs_dim) -> (B, act_dim)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int]):
        super().__init__()
        self.body = mlp(obs_dim, hidden, act_dim)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.body(obs))


def make_actor(obs_dim: int, act_dim: int, hidden: Sequence[int] = DEFAULT_HIDDEN,
               init_log_std: float = DEFAULT_INIT_LOG_STD, head_gain: float | None = None) -> ProbabilisticActor:
    """The §9 policy head as a ``ProbabilisticActor`` reading ``observation`` and writing ``action`` (and
    ``action_log_prob``). ``actor.module[0].module[0]`` is the :class:`MeanNet`, ``[1]`` the log-σ module.

    ``head_gain`` (``algo.init_head_gain``): the output layer of the mean gets an orthogonal init scaled by
    this gain and a zero bias, so the initial mean action is near 0 everywhere (the "small last policy
    layer" of Andrychowicz et al. 2021). With torque *increments* the default init's mean of 0.1-0.3 per
    decision, the same sign in every state, saturates the torques within a second and drives a
    from-scratch policy into the nearest wall; ``None`` keeps torch's default init."""
    mean = MeanNet(obs_dim, act_dim, hidden)
    if head_gain is not None:
        head = mean.body[-1]
        nn.init.orthogonal_(head.weight, gain=float(head_gain))
        nn.init.zeros_(head.bias)
    net = nn.Sequential(mean,
                        AddStateIndependentNormalScale(act_dim, scale_mapping="exp", init_value=init_log_std))
    module = TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"])
    return ProbabilisticActor(module, in_keys=["loc", "scale"], out_keys=["action"],
                              distribution_class=IndependentNormal, return_log_prob=True)


def make_critic(obs_dim: int, hidden: Sequence[int] = DEFAULT_HIDDEN) -> ValueOperator:
    """V_ψ(s): ``observation`` (B, obs_dim) -> ``state_value`` (B, 1)."""
    return ValueOperator(mlp(obs_dim, hidden, 1), in_keys=["observation"])


def mean_net(actor: ProbabilisticActor) -> MeanNet:
    return actor.module[0].module[0]


def log_std(actor: ProbabilisticActor) -> torch.Tensor:
    """The learnable log σ (act_dim,)."""
    return actor.module[0].module[1].state_independent_scale


@dataclass
class PolicyNets:
    actor: ProbabilisticActor
    critic: ValueOperator
    obs_dim: int
    act_dim: int
    hidden: tuple[int, ...]


def make_policy(cfg, obs_dim: int, act_dim: int, seed: int | None = None) -> PolicyNets:
    """Actor and critic from ``cfg.algo`` (``hidden``, ``init_log_std``). With ``seed`` the initial weights
    are drawn from that seed inside ``torch.random.fork_rng`` (the global RNG is left untouched)."""
    hidden = tuple(int(h) for h in cfg.algo.hidden)
    with torch.random.fork_rng(enabled=seed is not None):
        if seed is not None:
            torch.manual_seed(seed)
        actor = make_actor(obs_dim, act_dim, hidden, cfg.algo.init_log_std, cfg.algo.init_head_gain)
        critic = make_critic(obs_dim, hidden)
    return PolicyNets(actor, critic, obs_dim, act_dim, hidden)


# ---------------------------------------------------------------------------------------------- save / load
def save_policy(path: str | os.PathLike[str], actor: ProbabilisticActor, critic: ValueOperator, *,
                layout, mode: str, settings: Mapping[str, Any],
                config: Mapping[str, Any] | None = None, optimizer: torch.optim.Optimizer | None = None,
                git_commit: str = "unknown", extra: Mapping[str, Any] | None = None) -> Path:
    """Write a ``policy`` checkpoint (:func:`idc.checkpoint.save`: atomic, content-stable). Returns the path.

    ``settings`` must hold :data:`SETTING_KEYS`; ``config`` and ``extra`` must be plain
    dict/list/str/int/float/bool/None (``extra`` may hold Tensors; TypeError before anything is written).
    """
    if mode not in ("idc", "adm"):
        raise ValueError(f"mode must be 'idc' or 'adm', got {mode!r}")
    settings = {**OPTIONAL_SETTINGS, **settings}
    missing = [k for k in SETTING_KEYS if k not in settings]
    if missing:
        raise ValueError(f"settings lack {missing}")
    net = mean_net(actor)
    meta = {"obs_dim": int(net.body[0].in_features), "act_dim": int(net.body[-1].out_features),
            "hidden": [int(m.out_features) for m in net.body if isinstance(m, nn.Linear)][:-1],
            "layout": layout_record(layout), "mode": mode, "settings": {k: settings[k] for k in SETTING_KEYS}}
    state = {"optimizer": optimizer.state_dict() if optimizer is not None else None,
             "git_commit": str(git_commit), "extra": dict(extra or {})}
    return ckpt.save(path, CHECKPOINT_KIND, meta=meta,
                     tensors={"actor": actor.state_dict(), "critic": critic.state_dict()},
                     state=state, config=config)


_META = ("obs_dim", "act_dim", "hidden", "layout", "mode", "settings")


def read_checkpoint(path: str | os.PathLike[str]) -> dict:
    """The fields of a policy checkpoint (either version of :mod:`idc.checkpoint`) as one flat dict: ``actor``,
    ``critic``, ``obs_dim``, ``act_dim``, ``hidden``, ``layout``, ``mode``, ``settings``, ``optimizer``,
    ``config``, ``git_commit``, ``extra``. Errors: :func:`idc.checkpoint.load`'s."""
    c = ckpt.load(path, CHECKPOINT_KIND)
    absent = [k for k in _META if k not in c.meta] + [k for k in ("actor", "critic") if k not in c.tensors]
    if absent:
        raise ckpt.CorruptCheckpointError(f"{c.path}: policy checkpoint lacks {absent}")
    return {**c.meta, **c.tensors, "optimizer": c.state.get("optimizer"),
            "git_commit": c.state.get("git_commit", "unknown"), "extra": c.state.get("extra") or {},
            "config": c.config}


@dataclass
class LoadedPolicy:
    """A trained policy ready to act. ``act(obs)`` is the deterministic mean action."""

    actor: ProbabilisticActor
    critic: ValueOperator
    mode: str
    layout: dict[str, Any]  # the observation layout record (FeatureLayout.to_dict() form: names, scales, ...)
    settings: dict[str, Any]
    config: dict[str, Any] = field(default_factory=dict)
    git_commit: str = "unknown"
    optimizer_state: dict | None = None
    path: Path | None = None

    @property
    def obs_dim(self) -> int:
        return len(self.layout["names"])

    @property
    def act_dim(self) -> int:
        return int(mean_net(self.actor).body[-1].out_features)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action ``tanh(MLP(obs))``: obs (B, obs_dim) -> (B, act_dim) float64 in [-1, 1].

        The forward pass runs on the CPU with one intra-op thread (the thread count is restored after)."""
        obs = np.asarray(obs)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"act expects observations of shape (B, {self.obs_dim}), got {obs.shape}")
        threads = torch.get_num_threads()
        try:
            if threads != 1:
                torch.set_num_threads(1)
            with torch.inference_mode():
                a = mean_net(self.actor)(torch.as_tensor(obs, dtype=torch.float32))
        finally:
            if threads != 1:
                torch.set_num_threads(threads)
        return np.clip(a.numpy().astype(np.float64), -1.0, 1.0)


def layout_record(layout) -> dict[str, Any]:
    """The plain record of an observation layout: ``layout`` itself if it is a mapping, else its
    ``to_dict()`` (an :class:`idc.envs.observation.FeatureLayout`). The networks know only this data."""
    rec = dict(layout) if isinstance(layout, Mapping) else layout.to_dict()
    need = ("version", "names", "scales", "lows", "highs")
    if any(k not in rec for k in need):
        raise ValueError(f"layout record needs {need}, got {sorted(rec)}")
    n = len(rec["names"])
    if not all(len(rec[k]) == n for k in need[2:]):
        raise ValueError(f"layout {rec['version']}: names/scales/lows/highs lengths differ")
    return {"version": str(rec["version"]), "names": [str(x) for x in rec["names"]],
            **{k: [None if v is None else float(v) for v in rec[k]] for k in need[2:]}}


def layout_mismatch(code: Mapping[str, Any], saved: Mapping[str, Any]) -> str | None:
    """One line naming how the layout record ``saved`` differs from ``code`` (None if they are the same)."""
    if dict(code) == dict(saved):
        return None
    cv, sv = code["version"], saved["version"]
    if len(code["names"]) != len(saved["names"]):
        return (f"feature layout mismatch: saved {sv} has {len(saved['names'])} columns, "
                f"code {cv} has {len(code['names'])}")
    cols = ("names", "scales", "lows", "highs")
    for j in range(len(code["names"])):
        a, b = tuple(code[k][j] for k in cols), tuple(saved[k][j] for k in cols)
        if a != b:
            return f"feature layout mismatch at column {j}: saved {sv} {b}, code {cv} {a}"
    return f"feature layout mismatch: saved version {sv!r}, code {cv!r}"


def load_policy(path: str | os.PathLike[str], expected_layout=None) -> LoadedPolicy:
    """Load a checkpoint written by :func:`save_policy` (``torch.load(weights_only=True)``).

    Raises :class:`CheckpointError` (one line, naming the file) for a missing or corrupt file, a reward
    checkpoint, weights that do not fit their recorded shapes, or — with ``expected_layout`` — an observation
    layout other than the caller's (the message says which column differs).
    """
    path = Path(path)
    p = read_checkpoint(path)
    try:
        layout = layout_record(p["layout"])
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ckpt.CorruptCheckpointError(f"{path}: bad observation layout record "
                                          f"({ckpt.first_line(exc)})") from None
    if expected_layout is not None:
        why = layout_mismatch(layout_record(expected_layout), layout)
        if why is not None:
            raise ckpt.MismatchError(f"{path}: {why}")
    if len(layout["names"]) != int(p["obs_dim"]):
        raise ckpt.CorruptCheckpointError(f"{path}: layout has {len(layout['names'])} columns but the actor "
                                          f"takes {p['obs_dim']}")
    try:
        actor = make_actor(int(p["obs_dim"]), int(p["act_dim"]), tuple(p["hidden"]))
        critic = make_critic(int(p["obs_dim"]), tuple(p["hidden"]))
        actor.load_state_dict(p["actor"])
        critic.load_state_dict(p["critic"])
    except (RuntimeError, ValueError, TypeError, KeyError) as exc:
        raise ckpt.CorruptCheckpointError(f"{path}: weights do not fit the recorded shapes "
                                          f"({ckpt.first_line(exc)})") from None
    actor.eval()
    critic.eval()
    return LoadedPolicy(actor=actor, critic=critic, mode=str(p["mode"]), layout=layout,
                        settings={**OPTIONAL_SETTINGS, **dict(p["settings"])},
                        config=dict(p.get("config") or {}),
                        git_commit=str(p.get("git_commit", "unknown")), optimizer_state=p.get("optimizer"),
                        path=path)
