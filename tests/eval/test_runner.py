"""The evaluation runner: seeded pairing, outcomes, a no-pedestrian straight run, timing, one-env views."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from idc.config import load_config
from idc.eval import policies, runner
from idc.stages.sections import eval_scene_config, eval_sections

BASE = ["tracking.enabled=false", "profile=quick"]


def _setup(*overrides, scene="corridor", condition="reactive"):
    cfg = load_config([*BASE, f"eval.scenes=[{scene}]", *overrides])
    specs = policies.resolve_specs(cfg)
    scfgs = {scene: runner.scene_config(cfg, scene, eval_sections(cfg), condition)}
    return cfg, specs, runner.plan_jobs(cfg, scfgs, specs)


def _run(jobs):
    return [r for j in jobs for r in runner.run_chunk(j)]


def test_episode_seed_is_a_function_of_base_scene_and_index():
    s = runner.episode_seed(1000, "eth", 3)
    assert s == runner.episode_seed(1000, "eth", 3)
    others = {runner.episode_seed(1000, "eth", 4), runner.episode_seed(1000, "corridor", 3),
              runner.episode_seed(1001, "eth", 3)}
    assert s not in others and len(others) == 3


@pytest.mark.parametrize("visible", [False, True])
def test_same_seed_same_crowd_for_two_policies(visible):
    """Paired evaluation: goal_pd and social_force see identical tasks and crowds for the same seed: the whole
    crowd trajectory when the pedestrians ignore the robot, the initial crowd when they see it."""
    _, _, jobs = _setup("eval.policies=[goal_pd,social_force]", "eval.repeats=2", "eval.batch_size=2",
                        "eval.closeups=2", condition="reactive" if visible else "blind")
    res = {(r.row["policy"], r.row["episode"]): r for r in _run(jobs)}
    for k in (0, 1):
        a, b = res[("goal_pd", k)], res[("social_force", k)]
        assert a.row["seed"] == b.row["seed"]
        np.testing.assert_array_equal(a.trace["start"], b.trace["start"])
        np.testing.assert_array_equal(a.trace["goal"], b.trace["goal"])
        n = min(len(a.trace["t"]), len(b.trace["t"]))
        assert n > 10
        np.testing.assert_array_equal(a.trace["t"][:n], b.trace["t"][:n])
        np.testing.assert_array_equal(a.trace["ped_pos"][0], b.trace["ped_pos"][0])
        if not visible:
            np.testing.assert_array_equal(a.trace["ped_pos"][:n], b.trace["ped_pos"][:n])
        # ... while the robots themselves move differently
        assert not np.array_equal(a.trace["pose"][:n], b.trace["pose"][:n])
    # different seeds give different crowds, so the check above can fail
    c0, c1 = res[("goal_pd", 0)].trace["ped_pos"][0], res[("goal_pd", 1)].trace["ped_pos"][0]
    assert not np.allclose(c0, c1)


def test_outcomes_rates_and_timing_fields():
    _, _, jobs = _setup("eval.policies=[goal_pd,social_force]", "eval.repeats=3", "eval.batch_size=2",
                        scene="eth")
    rows = pd.DataFrame([r.row for r in _run(jobs)])
    assert len(rows) == 6
    assert set(rows["outcome"]) <= {"goal", "collision", "timeout"}
    assert sorted(rows[rows.policy == "goal_pd"]["episode"]) == [0, 1, 2]
    from idc.report import metrics

    for _, g in rows.groupby("policy"):
        r = metrics.outcome_rates(g["outcome"])
        assert r["completion_rate"] + r["collision_rate"] + r["timeout_rate"] == pytest.approx(1.0)
    for col in ("decision_ms", "decision_ms_p95", "decision_cpu_ms", "decision_cpu_ms_p95"):
        assert np.isfinite(rows[col]).all() and (rows[col] > 0).all(), col
    assert np.isfinite(rows["decision_ms_std"]).all() and (rows["decision_ms_std"] >= 0).all()
    assert (rows["n_decisions"] >= 1).all()
    # a collision is with a pedestrian or a wall; other outcomes name nothing
    assert (rows["collision_with"].fillna("").astype(str).ne("") == (rows["outcome"] == "collision")).all()


def test_straight_run_without_pedestrians_reaches_the_goal():
    """Corridor, no pedestrians, fixed task (1, 1) → (11, 7.5): a straight run, no collision.

    Every episode is the same, so both slots of a batch finish at the same step with one episode left to
    start: the refill must start it in one slot and leave the other idle."""
    _, _, jobs = _setup("scene.n_pedestrians=0", "scene=corridor",
                        "eval.policies=[goal_pd,social_force]", "eval.repeats=3", "eval.batch_size=3")
    jobs = [dataclasses.replace(j, batch_size=2) for j in jobs]
    rows = [r.row for r in _run(jobs)]
    assert sorted(r["episode"] for r in rows if r["policy"] == "goal_pd") == [0, 1, 2]
    d = np.hypot(10.0, 6.5)
    for row in rows:
        assert row["outcome"] == "goal"
        assert row["path_length"] == pytest.approx(d - 0.3, abs=0.05)  # stops within goal_eps = 0.3 m
        assert d / 1.2 < row["time_to_goal"] < d / 1.2 + 2.0  # cruise at v_pref = 1.2 m/s plus the ramp
        assert np.isnan(row["min_distance"])  # nobody to be near
        assert row["frac_center_below_1.2"] == 0.0


def test_env_view_matches_the_batched_sim():
    """A timed single-robot decision runs the batched code on one env: same state, same action."""
    _, specs, jobs = _setup("eval.policies=[goal_pd,social_force]", "eval.repeats=3", "eval.batch_size=3",
                            scene="eth")
    job = jobs[0]
    sim, _ = runner.build_sim(job, 3)
    sim.reset(np.arange(3), seeds=list(job.seeds))
    pols = [policies.make_policy(s) for s in specs]
    for _ in range(30):
        sim.step(pols[0].act(sim, sim.observe()))
    obs = sim.observe()
    for pol in pols:
        batched = pol.act(sim, obs)
        for i in range(3):
            view = runner.EnvView(sim, i)
            np.testing.assert_allclose(view.observe()[0], obs[i], rtol=0, atol=1e-12)
            np.testing.assert_allclose(pol.act(view, view.observe())[0], batched[i], rtol=0, atol=1e-9)
        wall, cpu = runner.time_decision(sim, 0, pol)
        assert wall > 0 and cpu > 0


def test_chunking_barely_changes_scripted_episodes():
    """Each env draws from its own generator: batch size and refill order change an episode only at
    round-off level (batched linear algebra), which is why the chunking is fixed by the config."""
    _, _, a = _setup("eval.policies=[goal_pd]", "eval.repeats=3", "eval.batch_size=3", "eval.timing_period=0")
    _, _, b = _setup("eval.policies=[goal_pd]", "eval.repeats=3", "eval.batch_size=2", "eval.timing_period=0")
    ra = pd.DataFrame(sorted((r.row for r in _run(a)), key=lambda r: r["episode"]))
    rb = pd.DataFrame(sorted((r.row for r in _run(b)), key=lambda r: r["episode"]))
    assert list(ra["outcome"]) == list(rb["outcome"]) and list(ra["seed"]) == list(rb["seed"])
    num = [c for c in ra.columns if pd.api.types.is_float_dtype(ra[c])]
    np.testing.assert_allclose(ra[num].to_numpy(), rb[num].to_numpy(), rtol=1e-9, atol=1e-9)


def test_point_mass_scripted_policies_run():
    _, specs, jobs = _setup("robot=point_mass", "eval.policies=[goal_pd,social_force]", "eval.repeats=2",
                              "eval.batch_size=2")
    assert {s.mode for s in specs} == {"adm"}
    rows = [r.row for r in _run(jobs)]
    assert {r["robot"] for r in rows} == {"point_mass"}
    assert all(np.isnan(r["energy"]) for r in rows)  # no torques, no energy proxy
    assert all(r["n_decisions"] >= 1 for r in rows)


def test_scene_config_keeps_overrides_of_the_composed_scene():
    cfg = load_config([*BASE, "scene=corridor", "scene.t_max=12.5"])
    assert eval_scene_config(cfg, "corridor").scene.t_max == 12.5
    eth = eval_scene_config(cfg, "eth")
    assert eth.scene.name == "eth" and eth.scene.n_pedestrians == 15
    assert eth.crowd.kind.value == "social_force" and eth.env.task.value == "fixed"
    assert dataclasses.asdict(cfg.robot) == dataclasses.asdict(eth.robot)
