"""Training machinery (idc.algos.rl.trainer): losses + GAE wiring, action limits through the env, exact resume,
social reward pick-up, non-finite losses, the §9 convergence criterion."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from idc.algos.rl import actor_critic as ac
from idc.algos.rl import trainer as rl
from idc.config import load_config
from idc.envs.nav_env import unpack
from idc.envs.observation import SOCIAL_LAYOUT
from idc.models import policy as pol
from idc.models.reward_net import RewardNet, save_reward
from idc.stages import rl_setup
from idc.stages.algo_params import update_params

TARGET = torch.tensor([0.5, -0.3])


class OneStep(EnvBase):
    """One-step bandit with context: obs ~ N(0, I_3), reward = -|a - TARGET|^2, always terminal."""

    _batch_locked = True

    def __init__(self, B: int = 32, seed: int = 0):
        super().__init__(batch_size=torch.Size([B]))
        self.gen = torch.Generator().manual_seed(seed)
        self.observation_spec = Composite(observation=Unbounded((B, 3)), shape=(B,))
        self.action_spec = Bounded(-1.0, 1.0, (B, 2))
        self.reward_spec = Unbounded((B, 1))
        flag = Categorical(2, (B, 1), dtype=torch.bool)
        self.done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=(B,))

    def _obs(self):
        return torch.randn(self.batch_size[0], 3, generator=self.gen)

    def _reset(self, td=None, **kw):
        f = torch.zeros(self.batch_size[0], 1, dtype=torch.bool)
        return TensorDict({"observation": self._obs(), "done": f, "terminated": f.clone(), "truncated": f.clone()},
                          self.batch_size)

    def _step(self, td):
        a = td["action"].clamp(-1, 1)
        r = -((a - TARGET) ** 2).sum(-1, keepdim=True)
        t = torch.ones(self.batch_size[0], 1, dtype=torch.bool)
        return TensorDict({"observation": self._obs(), "reward": r, "done": t, "terminated": t.clone(),
                           "truncated": torch.zeros_like(t)}, self.batch_size)

    def _set_seed(self, seed):
        self.gen.manual_seed(int(seed or 0))


def _mean_error(actor) -> float:
    obs = torch.randn(512, 3, generator=torch.Generator().manual_seed(99))
    with torch.no_grad():
        a = pol.mean_net(actor)(obs)
    return float(((a - TARGET) ** 2).sum(-1).mean())


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["a2c", "ppo"])
def test_one_step_problem_improves(algo):
    cfg = load_config([f"algo={algo}", "algo.lr=1e-2", "algo.minibatches=2", "algo.epochs=2",
                       "algo.normalize_advantage=false"])
    rl.setup_runtime()
    torch.manual_seed(0)
    actor, critic = pol.make_actor(3, 2, (32, 32)), pol.make_critic(3, (32, 32))
    up = update_params(cfg)
    gae = ac.make_gae(up, critic)
    optim = torch.optim.Adam([*actor.parameters(), *critic.parameters()], lr=cfg.algo.lr,
                             weight_decay=cfg.algo.weight_decay)
    coll = Collector(OneStep(), actor, frames_per_batch=256, total_frames=256 * 25,
                     exploration_type=ExplorationType.RANDOM, auto_register_policy_transforms=False)
    before = _mean_error(actor)
    for i, data in enumerate(coll):
        if i == 0:  # GAE on a terminal one-step problem: target = reward, advantage = reward - V(s)
            with torch.no_grad():
                gae(data)
                v = critic(data.select("observation").clone())["state_value"]
            assert torch.allclose(data["value_target"], data["next", "reward"], atol=1e-6)
            assert torch.allclose(data["advantage"], data["next", "reward"] - v, atol=1e-5)
        stats = ac.update(up, actor, critic, optim, gae, data)
        assert set(stats) == {"loss_policy", "loss_value", "entropy", "grad_norm"}
    coll.shutdown()
    after = _mean_error(actor)
    assert before > 0.1 and after < 0.2 * before, (before, after)
    assert stats["loss_value"] < 0.5


def test_convergence_criterion():
    rows = [{"loss_policy": -1.5, "loss_value": 0.4}] * 9
    assert not rl.converged(rows, 10, 1.0)  # fewer than 10 iterations
    assert rl.converged(rows + [{"loss_policy": 0.1, "loss_value": 0.2}], 10, 1.0)  # mean 0.935 < 1
    assert not rl.converged([{"loss_policy": -2.0, "loss_value": 0.1}] * 10, 10, 1.0)  # mean 1.05


def _cfg(tmp_path, *extra):
    return load_config([f"paths.root={tmp_path}", "tracking.enabled=false", "reward.social=false",
                        "algo.num_envs=4", "algo.frames_per_batch=80", "algo.eval_episodes=2", "env.t_max=3",
                        "algo=a2c", *extra])


@pytest.mark.parametrize("steps", [1, 5])
def test_torque_rate_limit_holds_in_a_trained_policy_rollout(tmp_path, steps):
    cfg = _cfg(tmp_path, f"env.decision_steps={steps}", "algo.lr=1e-2")
    tr = rl_setup.make_trainer(cfg)
    tr.iterate()  # a (briefly) trained policy
    tr.close()
    with torch.no_grad():  # wide exploration noise drives the increments into the [-1, 1] bounds
        pol.log_std(tr.nets.actor).fill_(math.log(2.0))
    env = rl_setup.make_train_env(cfg, seed=5)
    with set_exploration_type(ExplorationType.RANDOM):
        rollout = env.rollout(60, tr.nets.actor, break_when_any_done=False)
    before = unpack(rollout["log"].numpy())["torque"]  # at each decision (after any reset), (B, T, 4)
    after = unpack(rollout["next", "log"].numpy())["torque"]
    rate = np.abs(after - before) / (steps * cfg.env.control_dt)  # N m/s over the decision
    assert rate.size >= 4 * 60 * 4
    assert rate.max() <= 50.0 + 1e-6
    # the limit is actually reached (so the test can fail): 50 N m/s, or the whole box 2 tau_max per decision
    reachable = min(50.0, 2 * cfg.robot.tau_max / (steps * cfg.env.control_dt))
    assert rate.max() >= 0.75 * reachable
    assert np.abs(after).max() <= cfg.robot.tau_max + 1e-6


def _strip(rows):
    keep = ("wall_s", "fps", "train_fps", "collect_fps")
    return [{k: v for k, v in r.items() if k not in keep} for r in rows]


@pytest.mark.slow
def test_resume_gives_the_same_curves(tmp_path):
    cfg = _cfg(tmp_path, "algo=ppo", "algo.minibatches=2", "algo.epochs=2", "algo.eval_every=2")
    full = rl_setup.make_trainer(cfg)
    for _ in range(4):
        full.iterate()
    full.close()

    first = rl_setup.make_trainer(cfg)
    for _ in range(2):
        first.iterate()
    first.checkpoint(tmp_path / "ck.pt")
    first.close()
    del first
    torch.manual_seed(12345)  # anything the process did in between must not matter
    resumed = rl_setup.make_trainer(cfg)
    resumed.load_checkpoint(tmp_path / "ck.pt")
    for _ in range(2):
        resumed.iterate()
    resumed.close()
    a, b = _strip(full.curves), _strip(resumed.curves)
    assert len(a) == len(b) == 4
    for ra, rb in zip(a, b):
        assert ra.keys() == rb.keys()
        for k in ra:
            assert (ra[k] == rb[k]) or (math.isnan(ra[k]) and math.isnan(rb[k])), (ra["iteration"], k)
    for pa, pb in zip(full.nets.actor.parameters(), resumed.nets.actor.parameters()):
        assert torch.equal(pa, pb)


def test_resume_refuses_another_layout(tmp_path):
    tr = rl_setup.make_trainer(_cfg(tmp_path))
    tr.checkpoint(tmp_path / "ck.pt")
    other = rl_setup.make_trainer(_cfg(tmp_path, "env.yaw_mode=observe"))
    with pytest.raises(pol.CheckpointError, match="layout mismatch"):
        other.load_checkpoint(tmp_path / "ck.pt")
    with pytest.raises(pol.CheckpointError, match="no training checkpoint"):
        other.load_checkpoint(tmp_path / "none.pt")


def test_non_finite_loss_stops_and_keeps_the_checkpoint(tmp_path):
    tr = rl_setup.make_trainer(_cfg(tmp_path))
    tr.iterate()
    tr.checkpoint(tmp_path / "ck.pt")
    good = (tmp_path / "ck.pt").read_bytes()
    with torch.no_grad():
        next(iter(tr.nets.critic.parameters())).fill_(float("nan"))
    with pytest.raises(rl.NonFiniteLossError, match="iteration 2: non-finite") as ei:
        tr.iterate()
    tr.close()
    assert "\n" not in str(ei.value)
    assert (tmp_path / "ck.pt").read_bytes() == good
    fresh = rl_setup.make_trainer(_cfg(tmp_path))
    fresh.load_checkpoint(tmp_path / "ck.pt")
    assert fresh.iteration == 1


def test_social_reward_is_picked_up(tmp_path):
    cfg = _cfg(tmp_path, "reward.social=true")
    with pytest.raises(rl_setup.SocialRewardMissing, match="reward.social=false"):
        rl_setup.make_social_fn(cfg)
    torch.manual_seed(0)
    net = RewardNet(SOCIAL_LAYOUT.names, SOCIAL_LAYOUT.version, (8,))
    save_reward(tmp_path / "outputs" / "irl" / cfg.scene.name / "reward.pt", net)
    fn = rl_setup.make_social_fn(cfg)
    feats = np.random.default_rng(0).normal(size=(5, 24))
    with torch.no_grad():
        ref = net(torch.as_tensor(feats, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(fn(feats), ref, atol=1e-7)
    env = rl_setup.make_train_env(cfg, social_fn=fn)
    td = env.rollout(3, break_when_any_done=False)
    social = unpack(td["next", "terms"], "terms")["social"]
    assert torch.all(social < 0)  # R_theta in [-1, 0) enters every step
    assert rl_setup.make_social_fn(_cfg(tmp_path)) is None  # reward.social=false ignores the file


@pytest.mark.slow
def test_bc_warm_start_imitates_the_goal_pd_controller(tmp_path):
    from idc.controllers.goal_pd import scripted
    from idc.params import make_sim

    cfg = _cfg(tmp_path, "rl.bc_frames=1200", "rl.bc_epochs=40", "rl.bc_teacher=goal_pd", "rl.bc_rounds=1",
               "scene.n_pedestrians=0")
    nets = pol.make_policy(cfg, 30, 4, seed=0)
    sim = make_sim(cfg, batch_size=8, seed=99)
    sim.reset()  # episode starts: the PD controller asks for large increments toward the goal
    obs = torch.as_tensor(sim.observe(), dtype=torch.float32)
    target = torch.as_tensor(scripted(sim, "goal_pd", cfg.sim.kp, cfg.sim.kv, cfg.sim.v_pref, None),
                             dtype=torch.float32)

    def err():
        with torch.no_grad():
            return float(((pol.mean_net(nets.actor)(obs) - target) ** 2).mean())

    before = err()
    stats = rl_setup.pretrain_bc(cfg, nets)
    assert stats["bc_frames"] == 1200 and np.isfinite(stats["bc_value_mse"])
    assert err() < 0.5 * before, (before, err())
