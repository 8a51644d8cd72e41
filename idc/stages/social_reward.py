"""The one loader of a learned social reward checkpoint, for every stage that reads one (``idc rl train``'s
R_s, :func:`idc.stages.rl_setup.make_social_fn`; ``idc irl score``, :func:`idc.stages.irl.score`), and
:func:`quick_budget`, which tells a plumbing-only reward (trained at ``profile=quick``) from a usable one."""

from __future__ import annotations

from pathlib import Path

from idc.envs.observation import FeatureLayout, reward_layout_named
from idc.models.reward_net import CheckpointError, RewardNet, load_reward

__all__ = ["load_social_reward", "quick_budget"]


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


def quick_budget(path: str | Path) -> bool:
    """Whether the reward of ``path`` was trained with the ``quick`` profile's IRL budget: every ``irl`` key
    that ``conf/profile/quick.yaml`` sets has that value in the config the file records. Such a reward trains
    for seconds to check the plumbing (``make demo``); it is no usable walking reward."""
    import yaml

    from idc.config import CONF_DIR
    from idc.models.reward_net import read_reward_checkpoint

    quick = (yaml.safe_load((CONF_DIR / "profile" / "quick.yaml").read_text()) or {}).get("irl") or {}
    saved = read_reward_checkpoint(path).config.get("irl") or {}
    keys = [k for k in quick if k not in ("checkpoint_every", "workers")]  # how it ran, not what it learned
    return bool(keys) and all(saved.get(k) == quick[k] for k in keys)
