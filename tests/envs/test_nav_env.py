"""The batched simulator and its torchrl env: specs, determinism, timing, limits, contacts, episode ends."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from idc.config import load_config
from idc.controllers.goal_pd import goal_p_velocity, goal_pd_torque
from idc.envs.nav_core import TERMS
from idc.envs.nav_env import LOG_COLUMNS, unpack
from idc.params import make_env, make_sim
from idc.sim import fmwr
from idc.sim.crowd import make_crowd


def cfg(*ov):
    return load_config(["tracking.enabled=false", *ov])


@pytest.mark.parametrize("ov, obs_dim, act_dim", [
    ((), 30, 4), (("robot=point_mass",), 24, 2), (("env.yaw_mode=observe",), 33, 4),
    (("scene=corridor", "crowd=social_force"), 30, 4), (("env.decision_steps=5",), 30, 4),
])
def test_check_env_specs(ov, obs_dim, act_dim):
    env = make_env(cfg(*ov), batch_size=3)
    check_env_specs(env)
    td = env.rollout(20, break_when_any_done=False)
    assert td["next", "observation"].shape == (3, 20, obs_dim)
    assert td["action"].shape == (3, 20, act_dim)
    assert td["next", "log"].shape[-1] == len(LOG_COLUMNS)
    assert td["next", "terms"].shape[-1] == len(TERMS)
    assert torch.isfinite(td["next", "observation"]).all()


def _rollout(sim, seed_actions=0, n=150):
    rng = np.random.default_rng(seed_actions)
    sim.reset()
    obs, peds = [], []
    for _ in range(n):
        out = sim.step(rng.uniform(-1, 1, (sim.B, sim.act_dim)))
        obs.append(out["obs"])
        peds.append(sim.pedestrians()[0].copy())
        if sim.done.any():
            sim.reset(np.flatnonzero(sim.done))
    return np.stack(obs), np.stack(peds)


def test_same_seed_same_rollout_different_seed_different():
    c = cfg("crowd=social_force")
    a = _rollout(make_sim(c, batch_size=4, seed=3))
    b = _rollout(make_sim(c, batch_size=4, seed=3))
    d = _rollout(make_sim(c, batch_size=4, seed=4))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.allclose(a[0], d[0])


def test_seeded_episode_gives_the_same_crowd_whatever_the_policy():
    # robot-blind walkers: the whole crowd trajectory is a function of the seed
    c = cfg("crowd=social_force", "crowd.robot_visible=false", "env.task=fixed")
    sims = [make_sim(c, batch_size=2), make_sim(c, batch_size=2)]
    for s in sims:
        s.reset(seeds=[11, 12])
    for _ in range(60):
        sims[0].step(goal_pd_torque(sims[0]))
        sims[1].step(np.zeros((2, 4)))
        assert np.array_equal(sims[0].pedestrians()[0], sims[1].pedestrians()[0])


def test_pedestrians_that_see_the_robot_react_to_it_after_the_same_start():
    # the default social-force crowd sees the robot: the same seed gives the same start, then the crowds part
    c = cfg("crowd=social_force", "env.task=fixed")
    assert c.crowd.robot_visible
    sims = [make_sim(c, batch_size=2), make_sim(c, batch_size=2)]
    for s in sims:
        s.reset(seeds=[11, 12])
    assert np.array_equal(sims[0].pedestrians()[0], sims[1].pedestrians()[0])
    for _ in range(400):
        sims[0].step(goal_pd_torque(sims[0]))
        sims[1].step(np.zeros((2, 4)))
    assert not np.array_equal(sims[0].pedestrians()[0], sims[1].pedestrians()[0])


@pytest.mark.parametrize("n_ped", [0, 1, 3])
def test_observation_shape_and_padding_with_fewer_than_four_pedestrians(n_ped):
    sim = make_sim(cfg(f"scene.n_pedestrians={n_ped}"), batch_size=2)
    sim.reset()
    obs = sim.step(np.zeros((2, 4)))["obs"]
    assert obs.shape == (2, 30) and np.isfinite(obs).all()
    block = obs[:, 8:24].reshape(2, 4, 4)
    assert np.allclose(block[:, n_ped:, :2], 0.707)  # padding: 7.07 m / 10 m
    assert np.allclose(block[:, n_ped:, 2:], 0.0)


@pytest.mark.parametrize("steps, yaw_mode, scale, limit", [
    (1, "project", "null", 50.0), (5, "project", "null", 50.0), (1, "none", "null", 50.0),
    (5, "none", 1, 10.0),  # env.increment_scale=1: dtau_max = 1 N m per 0.1 s decision
])
def test_torque_rate_never_exceeds_its_bound(steps, yaw_mode, scale, limit):
    sim = make_sim(cfg(f"env.decision_steps={steps}", f"env.yaw_mode={yaw_mode}", "scene.n_pedestrians=0",
                       f"env.increment_scale={scale}"), batch_size=8)
    sim.reset()
    rng = np.random.default_rng(0)
    tau = sim.tau.copy()
    peak = 0.0
    for _ in range(200):
        sim.step(np.sign(rng.uniform(-1, 1, (8, 4))))  # bang-bang: the worst case
        rate = np.abs(sim.tau - tau) / sim.s.decision_dt
        assert rate.max() <= limit + 1e-9
        peak = max(peak, rate.max())
        assert np.abs(sim.tau).max() <= sim.robot.tau_max + 1e-12
        tau = sim.tau.copy()
        if sim.done.any():
            sim.reset(np.flatnonzero(sim.done))
            tau = sim.tau.copy()
    if yaw_mode == "none":  # unprojected bang-bang increments reach the bound (no torque saturation at rest)
        assert peak == pytest.approx(limit)


def test_project_mode_holds_the_heading():
    sim = make_sim(cfg("scene.n_pedestrians=0", "env.task=fixed"), batch_size=4)
    sim.reset()
    rng = np.random.default_rng(1)
    for _ in range(300):
        sim.step(rng.uniform(-1, 1, (4, 4)))
    assert np.abs(sim.q[:, 2]).max() < 1e-9


def test_no_wall_tunnelling_at_top_speed():
    """A point mass commanded at full speed into a wall every 0.4 s decision (0.85 m per decision, more than
    twice its radius) must stop at the wall: contact detected, never outside the walkable region."""
    c = cfg("robot=point_mass", "scene=corridor", "scene.n_pedestrians=0", "env.task=fixed",
            "scene.start=[6.0,4.25]", "scene.goal=[1.0,1.0]")
    sim = make_sim(c, batch_size=4)
    sim.reset()
    directions = np.array([[1, 1], [1, 0], [0, -1], [-1, 1]], float)
    for _ in range(30):
        out = sim.step(directions)
        assert sim.scene.contains(sim.q[:, :2]).all()
        if sim.done.all():
            break
    assert (out["outcome"] == 2).all()
    assert (sim.scene.wall_distance(sim.q[:, :2]) > 0).all()


def test_fmwr_full_torque_into_a_wall_is_a_collision():
    c = cfg("scene=corridor", "scene.n_pedestrians=0", "env.task=fixed", "scene.start=[6.0,4.25]",
            "scene.goal=[1.0,1.0]", "robot.tau_max=10.0", "robot.dtau_max=5.0")
    sim = make_sim(c, batch_size=1)
    sim.reset()
    while not sim.done.all():
        out = sim.step(np.ones((1, 4)))  # all wheels forward: straight toward +X
        assert sim.scene.contains(sim.q[:, :2]).all()
    assert out["outcome"][0] == 2 and out["terminated"][0] and not out["truncated"][0]
    # the robot stops at the contact point: its disc touches the wall x = 12 and does not overlap it
    assert sim.q[0, 0] == pytest.approx(12.0 - sim.robot.radius, abs=2e-3)


def test_goal_is_terminal_and_timeout_is_truncation():
    c = cfg("scene=corridor", "scene.n_pedestrians=0", "env.task=fixed")
    sim = make_sim(c, batch_size=2)
    sim.reset()
    while not sim.done.all():
        out = sim.step(goal_pd_torque(sim))
    assert (sim.outcome == 1).all() and out["terminated"].all() and not out["truncated"].any()
    assert np.allclose(out["raw_terms"]["completion"], 1.0)

    c = cfg("scene=corridor", "scene.n_pedestrians=0", "env.task=fixed", "env.t_max=1.0")
    sim = make_sim(c, batch_size=2)
    sim.reset()
    n = 0
    while not sim.done.all():
        out = sim.step(np.zeros((2, 4)))
        n += 1
    assert n == 50 and (sim.outcome == 3).all() and out["truncated"].all() and not out["terminated"].any()


def test_point_mass_reaches_goal_with_velocity_commands():
    sim = make_sim(cfg("robot=point_mass", "scene=corridor", "scene.n_pedestrians=0", "env.task=fixed"),
                   batch_size=1)
    sim.reset()
    n = 0
    while not sim.done.all():
        sim.step(goal_p_velocity(sim))
        n += 1
    assert sim.outcome[0] == 1
    assert abs(sim.s.decision_dt - 0.4) < 1e-12 and n * 0.4 >= np.hypot(10, 6.5) / 1.5


def test_reward_is_the_sum_of_weighted_terms_and_force_flag():
    sim = make_sim(cfg(), batch_size=4)
    sim.reset()
    out = sim.step(np.ones((4, 4)))
    assert np.allclose(out["reward"], sum(out["terms"].values()))
    assert np.allclose(out["terms"]["force"], 0.05 * out["raw_terms"]["force"])
    sim = make_sim(cfg("reward.force=false"), batch_size=4)
    sim.reset()
    out = sim.step(np.ones((4, 4)))
    assert np.abs(out["raw_terms"]["force"]).max() > 0 and np.allclose(out["terms"]["force"], 0.0)


def test_social_term_uses_the_learned_reward_scaled_by_the_decision_period():
    seen = {}

    def social_fn(feats):
        seen["shape"] = feats.shape
        return -0.5 * np.ones(feats.shape[0])

    sim = make_sim(cfg(), batch_size=3, social_fn=social_fn)
    sim.reset()
    out = sim.step(np.zeros((3, 4)))
    assert seen["shape"] == (3, 24)
    assert np.allclose(out["terms"]["social"], 1.0 * (0.02 / 0.4) * -0.5)


def test_pedestrians_are_exact_linear_interpolations_of_the_crowd_updates():
    """Positions at the 0.02 s control instants interpolate an independent run of the same crowd at 0.05 s."""
    c = cfg("scene.n_pedestrians=6", "env.task=fixed")
    sim = make_sim(c, batch_size=1, seed=5)
    sim.reset()
    ref = make_crowd("random_walk", sim.scene, 6, 1)
    # the sim's env 0 draws from default_rng([seed, 0]); with a fixed task the crowd reset is its first draw
    rngs = [np.random.default_rng([5, 0])]
    ref.reset(np.array([0]), rngs, np.stack([sim.start[:1], sim.goal[:1]], axis=1))
    states = [ref.pos.copy()]
    for _ in range(12):
        ref.step(np.array([0]), rngs)
        states.append(ref.pos.copy())
    for k in range(1, 25):  # t = 0.02 k
        sim.step(np.zeros((1, 4)))
        j = int(np.floor(0.02 * k / 0.05 + 1e-9))
        frac = 0.02 * k / 0.05 - j
        expect = states[j] + frac * (states[j + 1] - states[j])
        assert np.allclose(sim.pedestrians()[0], expect, rtol=0, atol=1e-12)


def test_log_columns_unpack_to_named_arrays():
    # no pedestrians and a fixed task in the middle of the corridor: no episode can end in 10 decisions
    env = make_env(cfg("scene=corridor", "scene.n_pedestrians=0", "env.task=fixed", "scene.start=[6.0,4.25]"),
                   batch_size=2)
    td = env.rollout(10, break_when_any_done=False)
    assert not td["next", "done"].any()
    log = unpack(td["next", "log"])
    assert log["pose"].shape == (2, 10, 3) and log["ped_dist"].shape == (2, 10, 4)
    assert torch.allclose(log["time"][..., 0], 0.02 * torch.arange(1, 11).expand(2, 10), atol=1e-5)
    assert torch.allclose(log["pose"][..., :2], td["next", "observation"][..., :2] * torch.tensor([12.0, 8.5]),
                          atol=1e-4)  # pose columns agree with the (normalised) state
    terms = unpack(td["next", "terms"], "terms")
    assert set(terms) == set(TERMS)
    total = sum(terms.values())
    assert torch.allclose(total, td["next", "reward"][..., 0], atol=1e-5)


def test_driving_force_logged_is_B_tau():
    sim = make_sim(cfg(), batch_size=2)
    sim.reset()
    out = sim.step(np.array([[1, 0.5, -0.2, 0.3], [0.1, 1, 1, 0.1]]))
    assert np.allclose(out["log"]["driving_force"], fmwr.world_force(sim.robot, sim.q[:, 2], sim.tau))


def test_torque_ramps_over_a_multi_step_decision():
    """With 5 control steps per decision the torque ramps linearly from the old to the new target, so it moves
    at most dtau_max per 0.02 s control step: a decision is the same motion as 5 RK4 control steps
    (fmwr.step) under the ramp's torques, and the ramp's steps stay within the limit."""
    sim = make_sim(cfg("env.decision_steps=5", "scene.n_pedestrians=0", "env.task=fixed"), batch_size=4)
    sim.reset()
    rng = np.random.default_rng(3)
    biggest, checked = 0.0, 0
    for _ in range(20):
        act = np.sign(rng.uniform(-1, 1, (4, 4)))
        q, qd, tau0 = sim.q.copy(), sim.qd.copy(), sim.tau.copy()
        tau1 = fmwr.update_torque(sim.robot, tau0, act, increment_scale=sim.s.torque_step,
                                  yaw_mode=sim.s.yaw_mode)
        for j in range(5):
            q, qd = fmwr.step(sim.robot, q, qd, tau0 + (j + 1) / 5 * (tau1 - tau0), dt=sim.s.control_dt)
        biggest = max(biggest, np.abs(tau1 - tau0).max() / 5)
        sim.step(act)
        if sim.done.any():  # a wall stopped an env inside the decision
            break
        np.testing.assert_allclose(sim.tau, tau1, rtol=0, atol=1e-12)
        np.testing.assert_allclose(sim.q, q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(sim.qd, qd, rtol=0, atol=1e-12)
        checked += 1
    assert checked >= 5
    assert biggest <= sim.robot.dtau_max + 1e-9
    assert biggest > 0.5 * sim.robot.dtau_max  # the limit is actually approached


@pytest.mark.parametrize("avoid", [True, False])
def test_random_walk_respawns_keep_clear_of_the_moving_robot(avoid):
    """MODEL.md §10.1: a respawned walker appears at least 1.5 m from the robot (the training crowd). The
    robot drives away from its start, so only its current position can explain the clearance. 32 envs x 750
    steps: the 24,000 env steps (and ~1000 respawns) of 8 x 3000, in a quarter of the Python step calls."""
    sim = make_sim(cfg("crowd=random_walk", "scene=corridor", "scene.n_pedestrians=12",
                       f"crowd.respawn_avoid_robot={str(avoid).lower()}"), batch_size=32)
    assert sim.s.respawn_avoid_robot is avoid
    sim.reset()
    near = far = 0
    for _ in range(750):
        before = sim.crowd.respawns.copy()
        sim.step(goal_pd_torque(sim))
        b, j = np.nonzero(sim.crowd.respawns > before)
        if b.size:
            d = np.hypot(*(sim.crowd.pos[b, j] - sim.q[b, :2]).T)
            near += int((d < 1.5).sum())
            far += int((d >= 1.5).sum())
        if sim.done.any():
            sim.reset(np.flatnonzero(sim.done))
    assert far > 50
    if avoid:
        assert near == 0
    else:  # without the rule, some respawns do land next to the robot (the check above can fail)
        assert near > 0


def test_social_force_crowd_stays_independent_of_the_robot():
    assert not make_sim(cfg("crowd=social_force"), batch_size=1).s.respawn_avoid_robot


@pytest.mark.parametrize("robot,dt", [("fmwr", 0.1), ("point_mass", 0.4)])
def test_time_term_costs_c_time_per_second_of_decision(robot, dt):
    # R_t = -decision period per decision, weighted by c_time: 0.2 x 0.1 s for the FMWR deciding every 5 x 0.02 s,
    # 0.2 x 0.4 s for the point mass; off (exactly 0, the paper's reward) when c_time = 0
    extra = ["env.decision_steps=5"] if robot == "fmwr" else []
    on = make_sim(cfg(f"robot={robot}", "reward.c_time=0.2", "reward.social=false", *extra), batch_size=2, seed=1)
    off = make_sim(cfg(f"robot={robot}", "reward.social=false", *extra), batch_size=2, seed=1)
    for sim in (on, off):
        sim.reset()
    act = np.zeros((2, on.act_dim))
    out_on, out_off = on.step(act), off.step(act)
    np.testing.assert_allclose(out_on["terms"]["time_cost"], [-0.2 * dt] * 2, rtol=1e-12)
    assert np.all(out_off["terms"]["time_cost"] == 0.0)
    np.testing.assert_allclose(out_on["reward"] - out_on["terms"]["time_cost"], out_off["reward"], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("robot", ["fmwr", "point_mass"])
def test_comfort_term_penalises_the_acceleration_above_the_limit(robot):
    # full-throttle actions from rest accelerate well above 0.3 m/s²: the term is -(|a| - a_c)/a_c x c_acc,
    # with |a| the logged acceleration of the decision; off (exactly 0) when c_acc = 0, the paper's reward
    on = make_sim(cfg(f"robot={robot}", "reward.c_acc=0.5", "reward.a_comfort=0.3", "reward.social=false"),
                  batch_size=2, seed=1)
    off = make_sim(cfg(f"robot={robot}", "reward.social=false"), batch_size=2, seed=1)
    for sim in (on, off):
        sim.reset()
    act = np.ones((2, on.act_dim))  # FMWR: equal torque increments on all wheels, a push along x; point
    for _ in range(5 if robot == "fmwr" else 1):  # mass: one velocity step from rest to full speed
        out_on, out_off = on.step(act), off.step(act)
    a = np.hypot(*out_on["log"]["acceleration"].T)
    assert np.all(a > 0.6)
    np.testing.assert_allclose(out_on["terms"]["comfort"], -0.5 * np.clip((a - 0.3) / 0.3, 0, 10), rtol=1e-9)
    assert np.all(out_off["terms"]["comfort"] == 0.0)
    np.testing.assert_allclose(out_on["reward"] - out_on["terms"]["comfort"], out_off["reward"], rtol=1e-9, atol=1e-12)
