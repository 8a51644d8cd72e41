"""A reward term added in one place (a registered function plus its weight entry in the reward config)
reaches RL training's env and the IRL loop's forward-RL envs with no other edit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from idc.algos.irl import ciirl
from idc.config import RewardConfig, load_config
from idc.envs import rewards
from idc.envs.nav_core import TERMS
from idc.errors import ConfigError
from idc.params import make_sim
from idc.stages import rl_setup


def _progress(b: rewards.StepBatch) -> np.ndarray:
    """A made-up term: minus the distance to what the goal vector points at, in units of 100 m."""
    return -np.hypot(b.goal_vec[:, 0], b.goal_vec[:, 1]) / 100.0


@pytest.fixture(params=[False, True], ids=["not-learner", "learner"])
def progress_term(request):
    """Register the term (``learner``: part of the IRL learner's reward too) for one test."""
    rewards.reward_term("progress", weight="c_prog", learner=request.param)(_progress)
    try:
        yield request.param
    finally:
        rewards.unregister_reward_term("progress")


def _with_entry(cfg, c_prog: float):
    """``cfg`` whose reward section has the one new config entry ``c_prog`` (a field of RewardConfig)."""
    plus = dataclasses.make_dataclass("RewardConfigPlus", [("c_prog", float, 0.0)], bases=(RewardConfig,))
    return dataclasses.replace(cfg, reward=plus(**{f.name: getattr(cfg.reward, f.name)
                                                   for f in dataclasses.fields(RewardConfig)}, c_prog=c_prog))


def _cfg(tmp_path):
    return load_config([f"paths.root={tmp_path}", "tracking.enabled=false", "reward.social=false",
                        "scene=corridor", "scene.n_pedestrians=3", "env.t_max=3", "algo.num_envs=2"])


def _steps(env, n=3):
    env.set_seed(0)
    td = env.rollout(n, break_when_any_done=False)
    return td["next", "terms"], td["next", "reward"][..., 0]


def test_a_new_term_reaches_rl_training_and_the_irl_forward_rl(tmp_path, progress_term):
    cfg = _with_entry(_cfg(tmp_path), c_prog=0.5)
    # RL training's env (the one the trainer's collector steps)
    env = rl_setup.make_train_env(cfg, seed=0)
    names = env.sim.term_names
    assert names == (*TERMS, "progress")
    assert env.observation_spec["terms"].shape[-1] == len(names)
    terms, reward = _steps(env)
    j = names.index("progress")
    assert (terms[..., j] < 0).all()  # weighted: 0.5 × the raw term, which is < 0 away from the goal
    np.testing.assert_allclose(reward.sum(), terms.sum(), rtol=1e-5)  # part of the reward

    # the step's raw term is the function of the state, weighted by the config entry
    sim = make_sim(cfg, batch_size=2, seed=1)
    sim.reset()
    out = sim.step(np.zeros((2, sim.act_dim)))
    pos = out["log"]["pose"][:, :2]
    np.testing.assert_allclose(out["raw_terms"]["progress"], -np.hypot(*(sim.goal - pos).T) / 100.0)
    np.testing.assert_allclose(out["terms"]["progress"], 0.5 * out["raw_terms"]["progress"])
    off = make_sim(_with_entry(_cfg(tmp_path), c_prog=0.0), batch_size=2, seed=1)
    off.reset()
    np.testing.assert_allclose(out["reward"] - off.step(np.zeros((2, sim.act_dim)))["reward"],
                               out["terms"]["progress"])

    # the IRL loop's forward-RL env (TE): computed and logged; weighted only if the term is a learner term
    te = ciirl.build_irl_env(cfg, "train_te", lambda f: np.zeros(len(f)))
    assert te.sim.term_names == names
    te_terms, _ = _steps(te)
    assert te.sim.s.weights.weight("c_prog") == (0.5 if progress_term else 0.0)
    assert ((te_terms[..., j] < 0).all() if progress_term else (te_terms[..., j] == 0).all())
    assert te.sim.s.weights.c_com == 0.0 and te.sim.s.weights.c_s == 1.0  # the rest of the learner's rule


def test_a_term_without_its_config_entry_is_a_config_error(tmp_path, progress_term):
    with pytest.raises(ConfigError, match=r"reward term 'progress' has no config entry reward\.c_prog"):
        make_sim(_cfg(tmp_path), batch_size=1)


def test_registry_refuses_duplicates():
    with pytest.raises(ValueError, match="already registered"):
        rewards.reward_term("force", weight="c_other")(_progress)
    with pytest.raises(ValueError, match="weight field 'c_f'"):
        rewards.reward_term("other", weight="c_f")(_progress)
    assert tuple(t.name for t in rewards.reward_terms()) == TERMS
    assert {t.name: t.weight for t in rewards.reward_terms()} == rewards.TERM_WEIGHT_FIELDS
