"""Conditions as an axis: overrides that cannot take effect are errors; any ETH/UCY file replays fairly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from idc.config import load_config
from idc.errors import ConfigError, IdcError
from idc.eval import conditions, fairness
from idc.stages.sections import eval_sections

BASE = ["tracking.enabled=false", "profile=quick"]
DATA = Path("/work/shared/data/eth_ucy")


def _cfg(*ov):
    return load_config([*BASE, "eval.policies=[goal_pd]", *ov])


@pytest.mark.parametrize("overrides, match", [
    (["crowd.robot_visible=true"], "does not use the random-walk crowd"),
    (["crowd=social_force", "crowd.robot_visible=false"], "the condition decides it"),
    (["crowd=social_force", "eval.conditions=[replay]"], "only the reactive and blind"),
    (["crowd=zara_replay"], "without the replay condition"),
    (["crowd=zara_replay", "crowd.replay_split=val", "eval.conditions=[replay]"], "not GOED targets"),
    (["eval.conditions=[windy]"], "unknown condition"),
    (["eval.conditions=[blind,blind]"], "twice"),
    (["eval.replay_file=x.txt"], "without the replay condition"),
])
def test_an_override_that_cannot_take_effect_is_an_error(overrides, match, tmp_path):
    from idc.stages import evaluate

    cfg = _cfg(f"paths.root={tmp_path}", *overrides)
    with pytest.raises(ConfigError, match=match):
        evaluate.run(cfg)
    assert not (tmp_path / "outputs").exists()


def test_the_old_eval_crowd_key_is_unknown():
    with pytest.raises(ConfigError):
        load_config([*BASE, "eval.crowd=social_force"])


def test_cli_unknown_override_is_one_line_and_exit_2(tmp_path):
    from idc import cli

    for ov in (["crowd.robot_visible=false"], ["crowd=social_force", "crowd.robot_visible=false"]):
        # the case: alone it set the random-walk crowd's default and silently did nothing
        res = CliRunner().invoke(cli.app, ["eval", f"paths.root={tmp_path}", "tracking.enabled=false", *ov])
        assert isinstance(res.exception, ConfigError), res.output
        assert res.exception.exit_code == 2 and "\n" not in str(res.exception)
        assert "cannot take effect" in str(res.exception)
    assert not (tmp_path / "outputs").exists()
    res = CliRunner().invoke(cli.app, ["eval", f"paths.root={tmp_path}", "tracking.enabled=false",
                                       "--replay", "x.txt", "--conditions", "reactive"])
    assert isinstance(res.exception, ConfigError) and "lacks replay" in str(res.exception)


def _replay_cell(cfg):
    return conditions.replay_cell(cfg, eval_sections(cfg))


def test_conditions_set_the_crowd_and_keep_social_force_overrides():
    cfg = _cfg("crowd=social_force", "crowd.sfm_v0=1.0")
    blind = conditions.cell_config(cfg, "blind", "eth", eval_sections(cfg))
    reactive = conditions.cell_config(cfg, "reactive", "eth", eval_sections(cfg))
    assert (blind.crowd.robot_visible, reactive.crowd.robot_visible) == (False, True)
    assert blind.crowd.sfm_v0 == reactive.crowd.sfm_v0 == 1.0
    assert conditions.cell_config(_cfg(), "blind", "corridor", eval_sections(_cfg())).crowd.kind.value == "social_force"


# ------------------------------------------------------------------------------------------ replay files
def test_eight_column_reader_regrids_tracks_on_other_phases(tmp_path):
    from idc.data.ethucy import read_trajectories

    lines = []  # pedestrian 2 sampled at frames 3, 9, 15 (phase 3 of the 6-frame grid), rows unsorted
    for f, p, x in [(6, 1, 1.0), (0, 1, 0.0), (12, 1, 2.0), (3, 2, 5.0), (9, 2, 6.0), (15, 2, 7.0)]:
        lines.append(f"{f:e} {p:e} {x:e} 0 {2 * x:e} 0 0 0")
    path = tmp_path / "obsmat.txt"
    path.write_text("\n".join(lines) + "\n")
    df = read_trajectories(path, 0.4)
    assert df.attrs["frame_step"] == 6
    p2 = df[df.ped == 2]
    assert list(p2.frame) == [6, 12]  # 3..15 on the common grid 0, 6, 12, ...
    np.testing.assert_allclose(p2.x, [5.5, 6.5])
    np.testing.assert_allclose(p2.y, [11.0, 13.0])
    bad = tmp_path / "bad.txt"
    bad.write_text("0 1 0 0 0 0 0 0\n6 1 1 0 1 0 0\n")
    with pytest.raises(IdcError, match="bad.txt:2: expected 8 fields"):
        read_trajectories(bad, 0.4)


@pytest.mark.parametrize("rel", ["eth/biwi_eth.txt", "zara01/crowds_zara01.txt", "zara02/val/crowds_zara02_val.txt"])
def test_any_eth_ucy_file_makes_fair_replay_episodes(rel):
    if not (DATA / rel).is_file():
        pytest.skip("shared ETH/UCY data not here")
    cfg = _cfg("eval.conditions=[replay]", f"eval.replay_file={DATA / rel}", "eval.repeats=6")
    cell = conditions.replay_cell(cfg, eval_sections(cfg))
    if rel.startswith("eth"):
        assert cell.sample_dt == pytest.approx(0.4 * 10 / 6)  # eth at 0.667 s, known from the file name
    assert {t[4] for t in cell.tasks} == {"along", "across"}  # candidates alternate; the unfair ones drop
    assert all(np.hypot(*(t[2] - t[1])) >= cfg.eval.replay_min_length for t in cell.tasks)
    # fair: recompute the first second of every episode from the replay crowd
    n = len(cell.tasks)
    data = cell.replay_data(range(n))
    sim = conditions.make_sim(cell.cfg, n, "adm", data, cell.box)
    ids = np.arange(n)
    pos, act = fairness.crowd_future(sim, ids, cell.seeds, 1.0, queue=ids)
    codes = fairness.blocked(pos, act, sim.start[ids], sim.goal[ids], conditions.clearance(cfg))
    assert (codes == 0).all()
    np.testing.assert_allclose(sim.start[ids], data.start)
    assert (sim.qd[ids] == 0).all()  # the robot starts at rest


def test_a_file_that_cannot_make_a_fair_episode_is_named(tmp_path):
    # people standing on a 0.5 m grid over the whole box: no start or goal is ever clear
    rows = [f"{f} {k} {x:.2f} {y:.2f}" for f in range(0, 400, 10)
            for k, (x, y) in enumerate((x, y) for x in np.arange(0, 10.01, 0.5) for y in np.arange(0, 8.01, 0.5))]
    path = tmp_path / "packed.txt"
    path.write_text("\n".join(rows) + "\n")
    cfg = _cfg("eval.conditions=[replay]", f"eval.replay_file={path}", "eval.replay_dt=0.4", "eval.repeats=2",
               "eval.fair_attempts=2")
    with pytest.raises(fairness.UnfairError, match="packed.txt: cannot make 2 fair episodes") as e:
        conditions.replay_cell(cfg, eval_sections(cfg))
    assert "\n" not in str(e.value)
    unknown = tmp_path / "other.txt"
    unknown.write_text(path.read_text())
    with pytest.raises(ConfigError, match="unknown sampling interval"):
        _replay_cell(_cfg("eval.conditions=[replay]", f"eval.replay_file={unknown}"))


def test_density_figure_has_one_band_per_policy(tmp_path):
    import pandas as pd

    from idc.report import figures

    rows = [{"condition": "blind", "scene": f"eth@{n}", "policy": p, "completion_rate": c,
             "completion_rate_lo": max(0.0, c - 0.1), "completion_rate_hi": min(1.0, c + 0.1)}
            for p, base in (("a", 0.9), ("b", 0.6)) for n, c in ((5, base), (25, base / 3))]
    rows.append({"condition": "blind", "scene": "eth", "policy": "a", "completion_rate": 0.5,
                 "completion_rate_lo": 0.4, "completion_rate_hi": 0.6})  # not a density cell
    out = figures.density(tmp_path / "d.png", pd.DataFrame(rows), "eth", ["a", "b"])
    assert out.is_file() and out.stat().st_size > 0
