"""The reward's memory layout (issue 22): σ + the own velocity one expert step earlier, in the env and loaders."""

from __future__ import annotations

import numpy as np
import pytest

from idc.config import load_config
from idc.envs import observation as O
from idc.envs.rewards import EXPERT_DT
from idc.params import make_sim


def test_memory_layout_extends_sigma_and_old_rewards_stay_loadable():
    lay = O.SOCIAL_MEMORY_LAYOUT
    assert lay.dim == 26 and lay.names[:24] == O.SOCIAL_LAYOUT.names and lay.version != O.SOCIAL_LAYOUT.version
    assert O.reward_layout_named(O.SOCIAL_LAYOUT.version, O.SOCIAL_LAYOUT.names) is O.SOCIAL_LAYOUT
    assert O.reward_layout_named(lay.version, lay.names) is lay
    with pytest.raises(ValueError, match="none of"):
        O.reward_layout_named("social-24-v0", O.SOCIAL_LAYOUT.names)
    with pytest.raises(ValueError, match="none of"):
        O.reward_layout_named(lay.version, O.SOCIAL_LAYOUT.names)
    raw = np.zeros((2, 24))
    raw[:, 22] = 3.0
    x = O.normalise_reward_input(O.social_memory_features(raw, [[1.5, -3.0], [0.0, 0.0]]), lay)
    np.testing.assert_allclose(x[:, 24:], [[1.0, -2.0], [0.0, 0.0]])  # velocities ÷ 1.5 m/s, not clipped
    np.testing.assert_allclose(x[:, :24], O.normalise_social(raw))


@pytest.mark.parametrize("robot", ["point_mass", "fmwr"])
def test_env_social_term_appends_the_velocity_one_expert_step_earlier(robot):
    seen = []

    def social_fn(feats):
        seen.append(np.array(feats))
        return -0.5 * np.ones(feats.shape[0])

    social_fn.memory = True
    c = load_config(["tracking.enabled=false", f"robot={robot}"])
    sim = make_sim(c, batch_size=3, social_fn=social_fn, seed=2)
    sim.reset()
    act = np.full((3, sim.act_dim), 0.7)
    out = sim.step(act)
    feats = seen[-1]
    assert feats.shape == (3, 26)
    log = out["log"]
    vel, acc = log["velocity"][:, :2], log["acceleration"][:, :2]
    assert np.abs(acc).max() > 0  # the robot accelerated: v_prev differs from v
    np.testing.assert_allclose(feats[:, 22:24], vel / O.VEL_SCALE, atol=1e-12)
    np.testing.assert_allclose(feats[:, 24:26], (vel - EXPERT_DT * acc) / O.VEL_SCALE, atol=1e-12)
