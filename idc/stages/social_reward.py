"""The one loader of a learned social reward checkpoint, for every stage that reads one (``idc rl train``'s
R_s, :func:`idc.stages.rl_setup.make_social_fn`; ``idc irl score``, :func:`idc.stages.irl.score`)."""

from __future__ import annotations

from pathlib import Path

from idc.envs.observation import FeatureLayout, reward_layout_named
from idc.models.reward_net import CheckpointError, RewardNet, load_reward

__all__ = ["load_social_reward"]


def load_social_reward(path: str | Path) -> tuple[RewardNet, FeatureLayout]:
    """The reward net of ``path`` and its input layout, one of :data:`idc.envs.observation.REWARD_LAYOUTS`
    (the 24-column σ, or σ with memory). Another layout, a wrong kind or a bad file is a one-line
    :class:`CheckpointError` naming the file."""
    net = load_reward(path)
    try:
        layout = reward_layout_named(net.layout_version, net.feature_names)
    except ValueError as exc:
        raise CheckpointError(f"{path}: {exc}") from None
    return net, layout
