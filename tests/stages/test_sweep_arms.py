"""idc rl sweep with arms: run names and summary rows, the rliable aggregates (equal to rliable called directly,
the same on every recomputation), Figs. 8-9 and curves_iqm.csv, the paired evaluation table, and one-line
errors for bad arms. One small sweep (2 arms x 2 seeds x 2 iterations, then a 2-repeat evaluation) runs once
through the real CLI in this process and serves the end-to-end tests."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from idc.config import load_config
from idc.errors import ConfigError, IdcError
from idc.report import aggregate
from idc.stages import sweep
from idc.stages import sweep_report as report
from tests.conftest import invoke_main
from tests.test_reliability import one_error_line

SEEDS = [0, 1]
REPS = 200
#: tiny runs as tests/test_ray.py trains them, the rf_ablation arms, and a 2-episode evaluation in one cell
TINY = ["profile=quick", "tracking.enabled=false", "reward.social=false", "env.t_max=4",
        "algo.frames_per_batch=120", "algo.eval_episodes=1", "algo.max_iterations=2",
        f"sweep.bootstrap_reps={REPS}", "eval.repeats=2", "eval.scenes=[eth]", "eval.figures=false",
        "eval.gif=false", "eval.timing_period=0", "eval.workers=1"]
NAME = "idc_sran-eth-random_walk"
ARMS = ["force_on", "force_off"]


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """``idc rl sweep sweep=rf_ablation --seeds 0,1`` on the tiny budgets: (root, exit code, stdout, stderr)."""
    root = tmp_path_factory.mktemp("sweep")
    code, out, err = invoke_main("rl", "sweep", "sweep=rf_ablation", "--seeds", "0,1", *TINY,
                                 f"paths.root={root}")
    assert code == 0, err
    return root, out


def _dest(root):
    return root / "outputs" / "rl" / f"sweep-{NAME}"


def test_arms_name_the_runs_and_the_summary_rows(swept):
    root, out = swept
    summary = pd.read_csv(_dest(root) / "summary.csv")
    assert list(summary["arm"]) == ["force_on", "force_on", "force_off", "force_off"]
    assert list(summary["seed"]) == [0, 1, 0, 1]
    runs = [f"{NAME}-{a}-s{s}" for a in ARMS for s in SEEDS]
    assert list(summary["run"]) == runs and (summary["iterations"] == 2).all()
    for run in runs:  # each run is its arm's composition: reward.force from the arm, the seed from the sweep
        text = (root / "outputs" / "rl" / run / "config.yaml").read_text()
        assert f"force: {'true' if 'force_on' in run else 'false'}" in text
        assert f"seed: {run[-1]}" in text and f"run_name: {run}" in text
    assert "arm force_on:" in out and "arm force_off:" in out and "IQM over seeds" in out


def _rliable_direct(values, reps, seed):
    """rliable's own calls, as its README shows them, with numpy's global generator seeded."""
    from rliable import library, metrics

    np.random.seed(seed)
    point, interval = library.get_interval_estimates(
        {"a": np.asarray(values, float)[:, None]}, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=reps)
    return float(point["a"][0]), float(interval["a"][0, 0]), float(interval["a"][1, 0])


def test_aggregates_are_rliable_on_the_seeds_matrix_and_reproducible(swept):
    root, _ = swept
    summary = pd.read_csv(_dest(root) / "summary.csv")
    saved = json.loads((_dest(root) / "metrics.json").read_text())
    assert saved["bootstrap"]["reps"] == REPS and sorted(saved["arms"]) == sorted(ARMS)
    for arm in ARMS:
        g = summary[summary["arm"] == arm]
        for col in ("final_completion", "best_completion", "final_tar"):
            a = saved["arms"][arm]
            want = _rliable_direct(g[col].to_numpy(float), REPS, 0)
            assert (a[f"{col}_iqm"], a[f"{col}_ci_lo"], a[f"{col}_ci_hi"]) == want, (arm, col)
            assert a[f"{col}_mean"] == pytest.approx(g[col].mean()) and a[f"{col}_n"] == 2
    again = report.arm_aggregates(summary, REPS, 0)
    assert again == report.arm_aggregates(summary, REPS, 0)  # bit-identical when recomputed
    assert again == saved["arms"]


def test_iqm_ci_is_rliable_seeded_and_leaves_the_global_generator_alone():
    x = np.random.default_rng(3).normal(size=9)
    before = np.random.get_state()[1].copy()
    got = aggregate.iqm_ci(x, 500, 7)
    assert np.array_equal(np.random.get_state()[1], before)
    assert got == _rliable_direct(x, 500, 7) == aggregate.iqm_ci(x, 500, 7)
    assert got != aggregate.iqm_ci(x, 500, 8)  # the seed reaches the resamples (the test can fail)
    from scipy import stats

    assert got[0] == pytest.approx(stats.trim_mean(x, 0.25)) and got[1] < got[0] < got[2]


def test_curve_iqm_ci_equals_rliable_point_by_point():
    from rliable import library, metrics

    c = np.random.default_rng(1).random((5, 7))
    iqm, lo, hi = aggregate.curve_iqm_ci(c, 300, 0)
    np.random.seed(0)
    point, interval = library.get_interval_estimates(
        {"a": c[:, None, :]}, lambda s: np.array([metrics.aggregate_iqm(s[..., t]) for t in range(s.shape[-1])]),
        reps=300)
    np.testing.assert_allclose(iqm, point["a"], rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.stack([lo, hi]), interval["a"], rtol=0, atol=1e-15)


def test_figures_and_curves_iqm(swept):
    root, _ = swept
    d = _dest(root)
    for fig in ("fig8_reward.png", "fig9_completion.png"):
        assert (d / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = pd.read_csv(d / "curves_iqm.csv")
    assert list(table.columns) == ["arm", "frames", "metric", "iqm", "lo", "hi"]
    assert len(table) == 2 * 2 * 2  # arms x metrics x evaluated iterations
    assert sorted(set(table["frames"])) == [120, 240]
    for arm in ARMS:
        curves = [pd.read_csv(root / "outputs" / "rl" / f"{NAME}-{arm}-s{s}" / "curves.csv") for s in SEEDS]
        for metric in ("tar", "eval_completion"):
            t = table[(table["arm"] == arm) & (table["metric"] == metric)]
            m = np.stack([c[metric].to_numpy(float) for c in curves])
            iqm, lo, hi = aggregate.curve_iqm_ci(m, REPS, 0)
            assert np.array_equal(t["iqm"].to_numpy(), iqm) and np.array_equal(t["lo"].to_numpy(), lo)
            assert np.array_equal(t["hi"].to_numpy(), hi)


def test_the_sweep_evaluates_every_policy_on_paired_episodes(swept):
    root, out = swept
    d = _dest(root)
    eps = pd.read_csv(d / "eval" / "episodes.csv")
    names = [f"{a}-s{s}" for a in ARMS for s in SEEDS]
    assert sorted(set(eps["policy"])) == sorted(names)
    assert (eps.groupby("policy")["episode"].apply(sorted).map(tuple) == (0, 1)).all()  # the same episodes
    paired = pd.read_csv(d / "paired.csv")
    assert len(paired) == 1 and paired.loc[0, "pairs"] == 2 * 2  # seeds x repeats
    pd.testing.assert_frame_equal(paired, report.paired_table(eps, ARMS, SEEDS, REPS, 0), check_dtype=False)
    md = (d / "paired.md").read_text()
    assert "| condition | scene | force_on | force_off | pairs |" in md and md.strip().splitlines()[-1] in out


def _synthetic_episodes():
    """Two arms x two seeds x 6 episodes in one cell; the outcomes make a wrong pairing visible: a-s0 reaches
    the goal in episodes 0-2, a-s1 in 0-5, b-s0 in 3-5, b-s1 in none."""
    goals = {"a-s0": {0, 1, 2}, "a-s1": set(range(6)), "b-s0": {3, 4, 5}, "b-s1": set()}
    rows = [{"condition": "blind", "scene": "eth", "policy": p, "episode": e,
             "outcome": "goal" if e in g else "collision"} for p, g in goals.items() for e in range(6)]
    return pd.DataFrame(rows)


def test_the_paired_table_pairs_seed_index_and_episode():
    from idc.report.metrics import mcnemar_exact

    t = report.paired_table(_synthetic_episodes(), ["a", "b"], [0, 1], 100, 0)
    r = t.loc[0]
    # seed 0: a wins 0-2, b wins 3-5; seed 1: a wins all six. Pooled: 12 pairs, 9 only a, 3 only b
    assert (r["pairs"], r["both"], r["only_a"], r["only_b"], r["neither"]) == (12, 0, 9, 3, 0)
    assert r["mcnemar_p"] == mcnemar_exact(9, 3)
    assert (r["a_completion_iqm"], r["a_ci_lo"], r["a_ci_hi"]) == aggregate.iqm_ci([0.5, 1.0], 100, 0)
    assert r["b_completion_iqm"] == 0.25 and r["a_episodes"] == 12
    md = report.paired_markdown(t, ["a", "b"], [0, 1], 100)
    assert "| blind | eth | 75% [50%, 100%] | 25% [0%, 50%] | 12 | 0 | 9 | 3 | 0 | 0.146 |" in md
    with pytest.raises(IdcError, match="no episodes of arm c"):
        report.paired_table(_synthetic_episodes(), ["a", "c"], [0, 1], 100, 0)


def test_curves_align_on_the_common_prefix():
    def curves(n, every=1):
        it = np.arange(1, n + 1)
        tar = np.where(it % every == 0, it * 1.0, np.nan)
        return pd.DataFrame({"iteration": it, "frames": it * 100, "tar": tar, "eval_completion": tar / 10})

    c = report.align("x", {0: curves(4), 1: curves(6)})
    assert list(c.iterations) == [1, 2, 3, 4] and c.truncated and c.last == [4, 6]
    assert c.values["tar"].shape == (2, 4) and "common prefix to iteration 4" in report._title({"x": c}, 10)
    c = report.align("x", {0: curves(6, 2), 1: curves(7, 2)})  # stopped at 6 and 7, evaluated at 2, 4, 6
    assert list(c.frames) == [200, 400, 600] and not c.truncated
    with pytest.raises(IdcError, match="other iterations"):
        report.align("x", {0: curves(6, 2), 1: curves(6, 3)})


def test_arm_configs_compose_and_replace_the_command_line_key():
    base = ["algo=a2c", "reward.force=true", "sweep.arms=[{name:p,overrides:['algo=ppo','reward.force=false']}]"]
    arms = sweep.arm_configs(load_config(base), base)
    assert arms["p"].algo.name.value == "ppo" and arms["p"].reward.force is False
    plain = load_config([])
    assert sweep.arm_configs(plain) == {"default": plain}  # no arms: the composed config, as before
    assert [c.rl.run_name for c in sweep.seed_configs(load_config(["sweep.seeds=[4]", *base]),
                                                      ["sweep.seeds=[4]", *base])] == [f"{NAME}-p-s4"]
    with pytest.raises(IdcError, match="needs the overrides"):
        sweep.arm_configs(load_config(base))


BAD_ARMS = [
    ('[{name:a,overrides:["reward.forse=true"]}]',
     "sweep.arms[0] (a): unknown config key 'reward.forse' (did you mean reward.force"),
    ('[{name:a,overrides:["algo=nope"]}]', "sweep.arms[0] (a): unknown choice 'nope' for config group 'algo'"),
    ('[{name:a,overrides:["reward.c_f=-1"]}]', "sweep.arms[0] (a): reward.c_f must be >= 0"),
    ('[{name:a,overrides:["seed=3"]}]', "sweep.arms[0] (a): 'seed=3' sets seed, which the sweep sets"),
    ("[{name:a},{name:a}]", "sweep.arms[1] (a): two arms are named a"),
    ("[{name:'a b'}]", "sweep.arms[0] (a b): name must be a word"),
    ("[]", "sweep.arms is empty"),
]


@pytest.mark.parametrize("arms, message", BAD_ARMS, ids=[m.split(":")[-1][:30] for _, m in BAD_ARMS])
def test_a_bad_arm_is_one_line_exit_2_and_writes_nothing(tmp_path, arms, message):
    root = tmp_path / "proj"
    code, _, err = invoke_main("rl", "sweep", "profile=quick", f"sweep.arms={arms}", f"paths.root={root}",
                               "tracking.enabled=false", "reward.social=false")
    assert code == 2, err
    assert one_error_line(err).startswith(f"error: {message}"), err
    assert not list(tmp_path.rglob("*"))  # nothing written, not even a folder


def test_a_bad_eval_config_fails_before_training(tmp_path):
    root = tmp_path / "proj"
    code, _, err = invoke_main("rl", "sweep", "profile=quick", "sweep.eval=true", "eval.conditions=[nope]",
                               f"paths.root={root}", "tracking.enabled=false", "reward.social=false")
    assert code == 2 and one_error_line(err).startswith("error: sweep.eval=true: eval.conditions: unknown")
    assert not list(tmp_path.rglob("*"))


def test_the_rf_ablation_recipe_sets_only_the_sweep():
    cfg, plain = load_config(["sweep=rf_ablation"]), load_config([])
    assert [(a.name, a.overrides) for a in cfg.sweep.arms] == [("force_on", ["reward.force=true"]),
                                                               ("force_off", ["reward.force=false"])]
    assert cfg.sweep.seeds == [0, 1, 2] and cfg.sweep.eval is True
    assert cfg.algo == plain.algo and cfg.reward == plain.reward  # no training recipe in it
    with pytest.raises(ConfigError):
        load_config(["sweep=rf_ablatio"])
