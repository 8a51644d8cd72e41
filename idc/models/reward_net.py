"""The learned social reward R_θ of MODEL.md §8.4 and its checkpoint format.

R_θ(σ) = ½ (tanh g_θ(σ) − 1) ∈ [−1, 0], where σ is the *normalised* 24-D social feature vector of
MODEL.md §5.3 and g_θ is a ReLU MLP (24 → 128 → 128 → 128 → 1 by default; A28 reads the paper's "three-layer
DNN" as three hidden layers, and ``hidden_sizes=(128, 128)`` gives the two-hidden-layer ablation).
The range [−1, 0] is the no-survival-bias choice of A21; the tanh bound plus the Adam L2 weight decay
(A29, :func:`make_reward_optimizer`) keeps the unidentifiable constant offset of R (§8.4) from drifting.

The network knows nothing about how σ is computed or normalised; it only records the feature names and the
layout version it was trained with, so a checkpoint that does not fit the caller's layout is refused at
load time (:func:`load_reward`) instead of silently producing rewards for permuted features.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from idc import checkpoint as ckpt
from idc.checkpoint import CheckpointError

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_KIND",
    "CheckpointError",
    "RewardCheckpoint",
    "RewardNet",
    "load_reward",
    "make_reward_optimizer",
    "n_parameters",
    "read_reward_checkpoint",
    "save_reward",
]

CHECKPOINT_KIND = "reward"
"""The :mod:`idc.checkpoint` kind of a reward checkpoint."""
CHECKPOINT_FORMAT = ckpt.VERSION
"""The :mod:`idc.checkpoint` version :func:`save_reward` writes."""

DEFAULT_HIDDEN_SIZES: tuple[int, ...] = (128, 128, 128)


class RewardNet(nn.Module):
    """R_θ(σ) = ½ (tanh g_θ(σ) − 1), MODEL.md §8.4.

    Args:
        feature_names: names of the input columns, in order (the 24 social features of §5.3 in the
            project; any non-empty list of unique names works). ``in_dim = len(feature_names)``.
        layout_version: version string of the feature layout (and its normalisation) the net is fed.
        hidden_sizes: widths of the hidden ReLU layers of g_θ; ``()`` makes g_θ affine.
        seed: if given, the initial weights are drawn (PyTorch's default init) from a generator seeded with
            it, inside ``torch.random.fork_rng`` so the global RNG state is left untouched; ``None`` uses
            the global RNG as ``nn.Linear`` does.

    Input ``sigma``: ``(..., in_dim)`` normalised features. Output: ``(...)`` rewards in [−1, 0]
    (dimensionless, per expert step of Δt_E = 0.4 s; A21 rescales it for other step sizes).
    """

    def __init__(
        self,
        feature_names: Sequence[str],
        layout_version: str,
        hidden_sizes: Sequence[int] = DEFAULT_HIDDEN_SIZES,
        seed: int | None = None,
    ) -> None:
        super().__init__()
        names = [str(n) for n in feature_names]
        if not names:
            raise ValueError("RewardNet needs at least one feature name")
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ValueError(f"RewardNet feature names must be unique; duplicated: {dup}")
        sizes = [int(h) for h in hidden_sizes]
        if any(h <= 0 for h in sizes):
            raise ValueError(f"hidden sizes must be positive, got {sizes}")
        self.feature_names: list[str] = names
        self.layout_version: str = str(layout_version)
        self.hidden_sizes: tuple[int, ...] = tuple(sizes)
        self.in_dim: int = len(names)

        if seed is None:
            self.g = self._make_mlp(self.in_dim, sizes)
        else:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(int(seed))
                self.g = self._make_mlp(self.in_dim, sizes)

    @staticmethod
    def _make_mlp(in_dim: int, sizes: Sequence[int]) -> nn.Sequential:
        layers: list[nn.Module] = []
        width = in_dim
        for h in sizes:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, 1))
        return nn.Sequential(*layers)

    def logits(self, sigma: torch.Tensor) -> torch.Tensor:
        """g_θ(σ): ``(..., in_dim) -> (...)``, unbounded."""
        if sigma.shape[-1] != self.in_dim:
            raise ValueError(
                f"RewardNet expects {self.in_dim} features in the last dim, got {tuple(sigma.shape)}"
            )
        return self.g(sigma).squeeze(-1)

    def forward(self, sigma: torch.Tensor) -> torch.Tensor:
        """R_θ(σ) ∈ [−1, 0]: ``(..., in_dim) -> (...)``."""
        return 0.5 * (torch.tanh(self.logits(sigma)) - 1.0)

    def extra_repr(self) -> str:
        return (
            f"in_dim={self.in_dim}, hidden_sizes={self.hidden_sizes}, layout_version={self.layout_version!r}"
        )


def make_reward_optimizer(net: nn.Module, lr: float = 5e-5, weight_decay: float = 1e-4) -> torch.optim.Adam:
    """Adam with L2 weight decay *inside* the gradient (PyTorch ``Adam(weight_decay=...)``, not AdamW), A29.

    The L2 term is the Gaussian prior log P(θ) of Wulfmeier et al. (MODEL.md §8.3); lr 5·10⁻⁵ and weight
    decay 10⁻⁴ are the paper's values [Q].
    """
    return torch.optim.Adam(net.parameters(), lr=lr, weight_decay=weight_decay)


# --------------------------------------------------------------------------------------------- checkpoints

def save_reward(
    path: str | os.PathLike[str],
    net: RewardNet,
    config: Mapping[str, Any] | None = None,
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """Write a ``reward`` checkpoint (:func:`idc.checkpoint.save`: atomic, content-stable; parent directories
    are created, a crash mid-write leaves any previous file untouched and no temp file behind).

    Tensors ``net`` (CPU state dict); meta ``hidden_sizes``, ``feature_names``, ``layout_version``; state
    ``extra`` (e.g. the IRL round, the feature normaliser's statistics); ``config``. ``config`` must be plain
    dict/list/str/int/float/bool/None, ``extra`` may also hold Tensors (TypeError otherwise, raised before
    anything is written). Returns the path written.
    """
    meta = {"hidden_sizes": list(net.hidden_sizes), "feature_names": list(net.feature_names),
            "layout_version": net.layout_version}
    return ckpt.save(path, "reward", meta=meta, tensors={"net": net.state_dict()},
                     state={"extra": dict(extra or {})}, config=config)


@dataclass
class RewardCheckpoint:
    """Everything :func:`save_reward` stored: the rebuilt net plus its config and extra dicts."""

    net: RewardNet
    config: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None


def _layout_diff(found: list[str], expected: list[str]) -> str:
    """One-line description of how two feature-name lists differ."""
    missing = [n for n in expected if n not in found]
    unexpected = [n for n in found if n not in expected]
    parts = []
    if missing:
        parts.append(f"missing from checkpoint: {missing}")
    if unexpected:
        parts.append(f"not expected: {unexpected}")
    if not parts and len(found) != len(expected):
        parts.append(f"checkpoint has {len(found)} features, expected {len(expected)}")
    if not parts:  # same names, different order
        i = next(i for i, (a, b) in enumerate(zip(found, expected, strict=True)) if a != b)
        parts.append(
            f"same names in a different order; first difference at column {i}: "
            f"checkpoint {found[i]!r}, expected {expected[i]!r}"
        )
    return "; ".join(parts)


def read_reward_checkpoint(
    path: str | os.PathLike[str],
    expected_feature_names: Sequence[str] | None = None,
    expected_layout_version: str | None = None,
) -> RewardCheckpoint:
    """Load a checkpoint written by :func:`save_reward` with ``torch.load(weights_only=True)``.

    Raises :class:`CheckpointError` (one line, naming the file) if the file is missing, unreadable or
    corrupt, is not a reward checkpoint, holds weights that do not fit its own recorded shapes, or — when
    ``expected_feature_names`` / ``expected_layout_version`` are given — was trained on another feature
    layout (the message says which names differ). The net is returned in eval mode on the CPU.
    """
    path = Path(path)
    c = ckpt.load(path, "reward")
    absent = [k for k in ("hidden_sizes", "feature_names", "layout_version") if k not in c.meta]
    absent += [] if "net" in c.tensors else ["net"]
    if absent:
        raise ckpt.CorruptCheckpointError(f"{path}: reward checkpoint lacks {absent}")
    payload = {**c.meta, "state_dict": c.tensors["net"]}

    names = [str(n) for n in payload["feature_names"]]
    if expected_feature_names is not None:
        expected = [str(n) for n in expected_feature_names]
        if names != expected:
            raise ckpt.MismatchError(f"{path}: feature layout mismatch ({_layout_diff(names, expected)})")
    version = str(payload["layout_version"])
    if expected_layout_version is not None and version != str(expected_layout_version):
        raise ckpt.MismatchError(
            f"{path}: feature layout version mismatch (checkpoint {version!r}, expected {expected_layout_version!r})"
        )

    try:
        net = RewardNet(names, version, hidden_sizes=payload["hidden_sizes"])
        net.load_state_dict(payload["state_dict"])
    except (RuntimeError, ValueError, TypeError) as exc:
        raise ckpt.CorruptCheckpointError(f"{path}: weights do not fit the recorded shapes "
                                          f"({ckpt.first_line(exc)})") from None
    net.eval()
    return RewardCheckpoint(net=net, config=dict(c.config), extra=dict(c.state.get("extra") or {}), path=path)


def load_reward(
    path: str | os.PathLike[str],
    expected_feature_names: Sequence[str] | None = None,
    expected_layout_version: str | None = None,
) -> RewardNet:
    """The :class:`RewardNet` of a checkpoint (see :func:`read_reward_checkpoint` for checks and errors)."""
    return read_reward_checkpoint(path, expected_feature_names, expected_layout_version).net


def n_parameters(net: nn.Module) -> int:
    """Number of trainable scalars (for logs and the A28 ablation)."""
    return int(sum(math.prod(p.shape) for p in net.parameters() if p.requires_grad))
