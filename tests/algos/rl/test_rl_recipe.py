"""The pieces of the labelled-deviation training recipe (conf/algo/ppo_fast.yaml): route guidance, the DAgger
warm start from a scripted teacher, critic warm-up, best-iterate selection, patience, the evaluation task."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from idc.config import load_config
from idc.controllers import sf_robot
from idc.errors import IdcError
from idc.models import policy as pol
from idc.params import make_sim
from idc.stages import rl_setup


def _cfg(tmp_path, *extra):
    return load_config([f"paths.root={tmp_path}", "tracking.enabled=false", "reward.social=false",
                        "algo.num_envs=4", "algo.frames_per_batch=80", "algo.eval_episodes=2", "env.t_max=3",
                        "algo=a2c", *extra])


# ------------------------------------------------------------------------------------------ guidance
@pytest.mark.parametrize("guidance", ["goal", "route"])
def test_route_guidance_points_the_goal_vector_at_the_corner_waypoint(tmp_path, guidance):
    cfg = _cfg(tmp_path, "env.task=fixed", f"env.guidance={guidance}", "scene.n_pedestrians=0")
    sim = make_sim(cfg, batch_size=1, seed=0)
    sim.reset()
    start, goal = np.array(cfg.scene.start), np.array(cfg.scene.goal)
    wp = np.array(cfg.scene.waypoints[0])
    want = (wp if guidance == "route" else goal) - start  # scene 1: the block hides the goal from the start
    obs = sim.observe()[0]
    cols = sim.layout.names
    got = np.array([obs[cols.index("goal_dx")], obs[cols.index("goal_dy")]])
    np.testing.assert_allclose(got, np.clip(want / 10.0, -1, 1), atol=1e-9)
    assert np.allclose(sim.target(), wp if guidance == "route" else goal)


def test_route_guidance_is_the_goal_where_nothing_blocks_it(tmp_path):
    cfg = _cfg(tmp_path, "scene=corridor", "env.task=fixed", "env.guidance=route", "scene.n_pedestrians=0")
    sim = make_sim(cfg, batch_size=1, seed=0)
    sim.reset()
    np.testing.assert_allclose(sim.target(), sim.goal)


def test_policy_files_carry_the_guidance_the_eval_env_must_use(tmp_path):
    cfg = _cfg(tmp_path, "env.guidance=route")
    tr = rl_setup.make_trainer(cfg)
    assert tr.settings()["guidance"] == "route"
    tr.save_policy(tmp_path / "p.pt")
    assert pol.load_policy(tmp_path / "p.pt").settings["guidance"] == "route"


# ------------------------------------------------------------------------------------------ teacher
def test_bc_teacher_names_and_parameters_are_checked(tmp_path):
    with pytest.raises(IdcError, match="rl.bc_teacher must be"):
        rl_setup.bc_teacher(_cfg(tmp_path, "rl.bc_teacher=orca"))
    with pytest.raises(IdcError, match="rl.bc_teacher_params"):
        rl_setup.bc_teacher(_cfg(tmp_path, "rl.bc_teacher=social_force", "+rl.bc_teacher_params.not_a_param=1"))


def test_social_force_teacher_acceleration_cap_limits_the_commanded_force(tmp_path):
    cfg = _cfg(tmp_path, "env.task=fixed", "scene.n_pedestrians=0", "env.decision_steps=1")
    sim = make_sim(cfg, batch_size=1, seed=0)
    sim.reset()
    free = sf_robot.torque_increments(sf_robot.SFRobotParams(), sim)
    capped = sf_robot.torque_increments(sf_robot.SFRobotParams(a_max=0.05), sim)
    # from rest the uncapped SFM asks for m̄ v0/τ ≈ 88 N: the increments saturate; 0.05 m/s² is ~1.8 N
    assert np.abs(free).max() == pytest.approx(1.0)
    assert np.abs(capped).max() < 0.1


@pytest.mark.slow
def test_dagger_rounds_label_the_students_own_states(tmp_path):
    cfg = _cfg(tmp_path, "rl.bc_frames=400", "rl.bc_rounds=3", "rl.bc_epochs=5", "rl.bc_teacher=social_force",
               "scene.n_pedestrians=3", "env.t_max=6")
    nets = pol.make_policy(cfg, 30, 4, seed=0)
    rounds = []
    stats = rl_setup.pretrain_bc(cfg, nets, progress=lambda r, rate, mse: rounds.append((r, mse)))
    assert [r for r, _ in rounds] == [0, 1, 2]
    assert stats["bc_rounds"] == 3 and stats["bc_frames"] == 3 * 400
    assert np.isfinite(stats["bc_action_mse"]) and np.isfinite(stats["bc_value_mse"])
    assert np.isfinite(stats["bc_student_completion"])


# ------------------------------------------------------------------------------------------ trainer
def test_critic_warmup_leaves_the_actor_untouched(tmp_path):
    tr = rl_setup.make_trainer(_cfg(tmp_path, "rl.critic_warmup=1", "algo.max_iterations=2"))
    try:
        a0 = {k: v.clone() for k, v in tr.nets.actor.state_dict().items()}
        c0 = {k: v.clone() for k, v in tr.nets.critic.state_dict().items()}
        tr.iterate()
        assert all(torch.equal(a0[k], v) for k, v in tr.nets.actor.state_dict().items())
        assert any(not torch.equal(c0[k], v) for k, v in tr.nets.critic.state_dict().items())
        tr.iterate()  # after the warm-up the actor learns
        assert any(not torch.equal(a0[k], v) for k, v in tr.nets.actor.state_dict().items())
    finally:
        tr.close()


def test_keep_best_saves_the_best_evaluated_iterate(tmp_path):
    tr = rl_setup.make_trainer(_cfg(tmp_path, "rl.keep_best=true", "algo.lr=1e-2", "algo.max_iterations=4"))
    try:
        snaps = {}
        for _ in range(4):
            tr.iterate()
            snaps[tr.iteration] = {k: v.clone() for k, v in tr.nets.actor.state_dict().items()}
    finally:
        tr.close()
    rows = [r for r in tr.curves if np.isfinite(r["tar"])]
    best = max(rows, key=lambda r: (r["eval_completion"], r["tar"]))
    assert tr.best["iteration"] == best["iteration"]
    tr.save_policy(tmp_path / "best.pt", which="best")
    tr.save_policy(tmp_path / "last.pt", which="last")
    loaded = pol.read_checkpoint(tmp_path / "best.pt")
    assert loaded["extra"]["best_iteration"] == best["iteration"]
    for k, v in snaps[best["iteration"]].items():
        assert torch.equal(loaded["actor"][k], v)
    last = pol.read_checkpoint(tmp_path / "last.pt")
    for k, v in snaps[4].items():
        assert torch.equal(last["actor"][k], v)


def test_patience_stops_after_evaluations_without_a_better_iterate(tmp_path):
    tr = rl_setup.make_trainer(_cfg(tmp_path, "rl.keep_best=true", "rl.patience=2", "algo.max_iterations=100"))
    nan = float("nan")
    tr.best = {"iteration": 3, "completion": 0.5, "tar": 1.0}
    tr.curves = [{"iteration": i, "tar": t} for i, t in ((3, 1.0), (4, nan), (5, 0.2))]
    tr.iteration = 5
    assert tr.should_stop() is None  # one evaluation since the best
    tr.curves.append({"iteration": 6, "tar": 0.1})
    tr.iteration = 6
    assert tr.should_stop() == "patience"


def test_eval_task_overrides_the_training_task(tmp_path):
    tr = rl_setup.make_trainer(_cfg(tmp_path, "env.task=random", "rl.eval_task=fixed"))
    assert tr.env.sim.s.task == "random" and tr.eval_sim.s.task == "fixed"
    with pytest.raises(IdcError, match="rl.eval_task"):
        rl_setup.make_trainer(_cfg(tmp_path, "rl.eval_task=sometimes"))


def test_adm_fast_keeps_the_point_mass_baseline_free_of_the_torque_robots_smoothness_keys(tmp_path):
    cfg = load_config([f"paths.root={tmp_path}", "algo=adm_fast"])
    assert cfg.reward.c_acc == 0.0 and cfg.rl.bc_launch_time == 0.0 and cfg.env.increment_scale is None
    # the teacher's acceleration cap shapes only the torque robot's commands, not the point mass's
    sim = make_sim(load_config([f"paths.root={tmp_path}", "algo=adm_fast", "env.task=fixed"]), batch_size=2, seed=0)
    sim.reset()
    a = sf_robot.velocity_commands(sf_robot.SFRobotParams(a_max=0.27, v0=0.9), sim)
    b = sf_robot.velocity_commands(sf_robot.SFRobotParams(a_max=0.4, v0=0.9), sim)
    np.testing.assert_array_equal(a, b)
