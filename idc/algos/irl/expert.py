"""The expert side of the IRL loop: GOED rows as RewardNet inputs B_E and the expert's visitation histogram
(MODEL.md §8.5), and the monitor's floor (held-out experts scored like the learner)."""

from __future__ import annotations

import numpy as np

from idc.algos.irl import reward_loss

__all__ = ["expert_arrays", "expert_reference_l_sq"]


def expert_arrays(goed, max_steps: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """From GOED rows (a DataFrame with raw σ columns ``f00``–``f23``, ``episode``, ``step``): the
    normalised σ (N, 24) (B_E, every row) and the expert's 750-cell visitation histogram (ρ uses each
    episode's first-row goal distance as ‖d_0‖).

    ``max_steps``: the histogram counts only each episode's first ``max_steps`` rows, like with like with the
    sampled learner episodes, which are cut after ``irl.sample_max_steps`` decisions (7 of the 279 ZARA
    training episodes are longer than 150 steps, up to 583, mostly standing, and hold 12 % of the rows)."""
    from idc.envs.observation import normalise_social

    cols = [f"f{i:02d}" for i in range(24)]
    df = goed.sort_values(["episode", "step"], kind="stable")
    raw = df[cols].to_numpy(np.float64)
    d = np.hypot(raw[:, 0], raw[:, 1])
    d0 = df.assign(_d=d).groupby("episode")["_d"].transform("first").to_numpy(np.float64)
    keep = np.ones(len(df), bool) if max_steps is None else \
        df.groupby("episode").cumcount().to_numpy() < int(max_steps)
    hist = reward_loss.features_histogram(raw[keep], np.maximum(d0[keep], 1e-6))
    return normalise_social(raw), hist


def expert_reference_l_sq(goed, expert_hist: np.ndarray, estimator: str = "plugin",
                          max_steps: int | None = None) -> float:
    """L_sq of real expert episodes ``goed`` (normally the validation split) against ``expert_hist``, with
    the monitor's estimator (one cluster per episode, the first ``max_steps`` rows of each): what a
    learner that walked exactly like the held-out pedestrians would score, i.e. the monitor's floor."""
    cols = [f"f{i:02d}" for i in range(24)]
    df = goed.sort_values(["episode", "step"], kind="stable")
    if max_steps is not None:
        df = df[df.groupby("episode").cumcount().to_numpy() < int(max_steps)]
    raw = df[cols].to_numpy(np.float64)
    d = np.hypot(raw[:, 0], raw[:, 1])
    d0 = df.assign(_d=d).groupby("episode")["_d"].transform("first").to_numpy(np.float64)
    cells = reward_loss.cell_index(reward_loss.descriptor_from_features(raw, np.maximum(d0, 1e-6)))
    if estimator == "unbiased" and df["episode"].nunique() > 1:
        return max(reward_loss.squared_error_unbiased(expert_hist, cells, df["episode"].to_numpy()), 0.0)
    return reward_loss.squared_error(expert_hist, reward_loss.visitation_histogram(cells))
