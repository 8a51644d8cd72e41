"""``idc.stages.evaluate.run`` end to end on the quick profile (in-process), and the report tables."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from idc.config import load_config
from idc.report import tables


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    from idc.stages import evaluate

    root = tmp_path_factory.mktemp("eval")
    # two episodes per cell, one close-up and GIF frames 3 s apart: every output, at a third of the cost
    cfg = load_config([f"paths.root={root}", "tracking.enabled=false", "profile=quick",
                       "eval.policies=[goal_pd,social_force]", "eval.repeats=2", "eval.batch_size=2",
                       "eval.closeups=1", "eval.gif_dt=3.0"])
    return cfg, evaluate.run(cfg), root / "outputs" / "eval"


@pytest.mark.slow
def test_stage_writes_every_output(evaluated):
    cfg, result, dest = evaluated
    top = ["episodes.csv", "summary.csv", "paired.csv", "table.md", "metrics.json", "config.yaml",
           "fig_acc_bars.png", "fairness.csv"]
    per_scene = ["episodes.csv", "summary.csv", "table.md", "fig_trajectories.png", "fig_velocities.png",
                 "fig_accelerations.png", "fig_distances.png"]
    per_policy = ["fig_torques_{}.png", "fig_closeups_{}.png", "anim_{}.gif"]
    expected = [dest / f for f in top]
    for scene in cfg.eval.scenes:
        expected += [dest / "reactive" / scene / f for f in per_scene]
        expected += [dest / "reactive" / scene / f.format(p) for f in per_policy for p in cfg.eval.policies]
    missing = [str(p) for p in expected if not p.is_file() or p.stat().st_size == 0]
    assert not missing
    assert not list(dest.rglob("*.tmp*"))  # atomic writes leave no temporaries
    assert result.stage == "eval" and "completion" in result.message


@pytest.mark.slow
def test_stage_tables_are_consistent(evaluated):
    cfg, _, dest = evaluated
    df = pd.read_csv(dest / "episodes.csv")
    assert len(df) == cfg.eval.repeats * len(cfg.eval.scenes) * 2
    # paired: the same seeds for both policies in each scene
    assert set(df["condition"]) == {"reactive"}
    for _, g in df.groupby("scene"):
        s = g.groupby("policy")["seed"].apply(list)
        assert s["goal_pd"] == s["social_force"]
    summary = pd.read_csv(dest / "summary.csv")
    total = summary["completion_rate"] + summary["collision_rate"] + summary["timeout_rate"]
    np.testing.assert_allclose(total, 1.0)
    assert (summary["n"] == cfg.eval.repeats).all()
    table = (dest / "table.md").read_text()
    assert "## Table 1 — reactive · scene 1" in table and "## Table 1 — reactive · scene 2" in table
    assert "| candidates filtered as unfair |" in table and "## Paired completion against social_force" in table
    assert "not computed (needs both idc_sran and adm_rl)" in table
    m = json.loads((dest / "metrics.json").read_text())
    assert set(m) == {"reactive"} and set(m["reactive"]) == set(cfg.eval.scenes)
    assert 0.0 <= m["reactive"]["eth"]["goal_pd"]["completion_rate"] <= 1.0
    assert "comp_time_ms_mean" not in m["reactive"]["corridor"]["social_force"]  # a timing: in timing_summary.csv
    timing = pd.read_csv(dest / "timing_summary.csv").set_index(["condition", "scene", "policy"])
    assert timing.loc[("reactive", "corridor", "social_force"), "comp_time_ms_mean"] > 0
    assert not [c for c in summary.columns if "comp_time" in c or "decision_ms" in c]
    head = json.loads((dest / "headline.json").read_text())
    assert head == {"completion": {}}  # no learned policy here: the headline is the learned policies' rates


@pytest.mark.slow
def test_peak_ratio_and_table_with_paper_policies(evaluated):
    """With idc_sran and adm_rl in the summary, the table reports their peak-|a| ratio per scene."""
    cfg, _, dest = evaluated
    df = pd.read_csv(dest / "episodes.csv")
    df["policy"] = df["policy"].map({"goal_pd": "idc_sran", "social_force": "adm_rl"})
    names = ["idc_sran", "adm_rl"]
    cells = [f"reactive/{s}" for s in cfg.eval.scenes]
    summary = tables.summary_frame(df, cells, names, n_boot=50)
    ratio = tables.peak_ratio(summary)
    for scene in cfg.eval.scenes:
        g = summary[summary.scene == scene].set_index("policy")["acc_max_log_mean"]
        assert ratio[f"reactive/{scene}"] == pytest.approx(g["idc_sran"] / g["adm_rl"])
    info = {"repeats": cfg.eval.repeats, "crowd": "social_force", "task": "fixed", "robots": {}}
    table = tables.table_markdown(summary, info, ratio)
    assert "## Peak acceleration, IDC-SRAN / ADM-RL" in table
    assert f"{100 * ratio['reactive/eth']:.1f}%" in table
    got = tables.metrics_json(summary, ratio)["peak_acceleration_ratio"]["reactive/eth"]
    assert got == pytest.approx(ratio["reactive/eth"])


def test_bad_eval_settings_are_config_errors(tmp_path):
    from idc.errors import ConfigError
    from idc.stages import evaluate

    for ov in ("eval.repeats=0", "eval.figure_episode=7", "eval.scenes=[eth,eth]", "eval.scenes=[nowhere]"):
        with pytest.raises(ConfigError):  # eval.repeats=0 is refused by load_config itself (config.RULES)
            evaluate.run(load_config([f"paths.root={tmp_path}", "tracking.enabled=false", "profile=quick",
                                      "eval.policies=[goal_pd]", ov]))
    assert not (tmp_path / "outputs").exists()  # nothing written


def test_mcnemar_and_paired_counts():
    assert tables.mcnemar_exact(0, 0) == 1.0
    assert tables.mcnemar_exact(0, 5) == pytest.approx(2 / 32)  # 2 · 0.5^5
    assert tables.mcnemar_exact(3, 3) == 1.0
    assert tables.mcnemar_exact(1, 9) == pytest.approx(2 * 11 / 1024)
    df = pd.DataFrame({"condition": ["blind"] * 6, "scene": ["s"] * 6, "policy": ["a"] * 3 + ["b"] * 3,
                       "episode": [0, 1, 2] * 2, "outcome": ["goal", "goal", "collision", "goal", "collision", "goal"]})
    p = tables.paired_outcomes(df, ["blind/s"], ["a", "b"]).iloc[0]
    assert (p["reference"], p["pairs"], p["both"], p["only_reference"], p["only_policy"], p["neither"]) == \
        ("a", 3, 1, 1, 1, 0)
    # the SF robot is the reference whenever it is evaluated
    df["policy"] = df["policy"].map({"a": "idc_sran", "b": "social_force"})
    p = tables.paired_outcomes(df, ["blind/s"], ["idc_sran", "social_force"]).iloc[0]
    assert (p["reference"], p["policy"], p["only_reference"], p["only_policy"]) == ("social_force", "idc_sran", 1, 1)
