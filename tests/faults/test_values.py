"""Fault tier (issue 38, values): extreme and meaningless numbers end in one line, before anything is written.

* config values: every numeric field declares its range beside it (:func:`idc.config.num`); a bad value or a
  broken rule between keys is one line naming the key, the value and the valid range, exit 2, no traceback,
  no folder, through the real entry point (:func:`idc.cli.main`, in-process);
* trajectories: the ETH/UCY reader bounds coordinates and speeds (``idc.data.ethucy.COORD_MAX`` /
  ``SPEED_MAX``) and names the file:line of the first bad row, for ``idc irl score``, ``idc eval --replay``
  and the data layer ``idc goed build`` reads through; every real file passes.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path

import numpy as np
import pytest

from idc import config as C
from idc.data.ethucy import (
    COORD_MAX,
    DEFAULT_DT,
    SCENE_FILES,
    SPEED_MAX,
    DataFormatError,
    read_scene,
    read_trajectories,
)
from tests.conftest import DATA_SOURCE, invoke_main, one_error_line

pytestmark = pytest.mark.faults


# --------------------------------------------------------------------------------------------- declarations
def _sections(schema=C.Config):
    yield schema
    hints = typing.get_type_hints(schema)
    for f in dataclasses.fields(schema):
        tp = hints[f.name]
        for arg in (tp, *typing.get_args(tp), *(a for b in typing.get_args(tp) for a in typing.get_args(b))):
            if dataclasses.is_dataclass(arg):
                yield from _sections(arg)


def _is_numeric(tp) -> bool:
    if tp in (int, float):
        return True
    return typing.get_origin(tp) in (typing.Union, list, dict) and any(
        _is_numeric(a) for a in typing.get_args(tp) if a is not type(None) and a is not str)


def test_every_numeric_field_of_every_config_dataclass_declares_its_range():
    """A new int/float field (plain, Optional, in a list or dict) without ``num(RULE, ...)`` fails here."""
    seen, missing = 0, []
    for schema in set(_sections()):
        hints = typing.get_type_hints(schema)
        for f in dataclasses.fields(schema):
            if _is_numeric(hints[f.name]):
                seen += 1
                if not isinstance(f.metadata.get("rule"), C.Rule):
                    missing.append(f"{schema.__name__}.{f.name}")
    assert missing == [] and seen > 150, missing
    # the declarations are the one table: RULES (validation, docs/CONFIG.md) is collected from them
    assert C.RULES == C.declared_rules(C.Config)
    assert set(C.RULES) == set(C.numeric_leaves())
    assert C.RULES["seed"] == C.Rule(lo=0, hi=2**63 - 1, integer=True)
    # a scene coordinate has the bound of a recorded one
    assert C.RULES["scene.polygon"] == C.COORD == C.Rule(lo=-COORD_MAX, hi=COORD_MAX)


def test_a_rule_states_a_seeds_bound_in_full_and_takes_huge_integers():
    seed = C.RULES["seed"]
    assert seed.describe() == "in [0, 9223372036854775807] (a whole number)"
    assert seed.allows(2**63 - 1) and not seed.allows(2**63) and not seed.allows(10**400)
    assert not C.RULES["algo.lr"].allows(float("inf")) and not C.RULES["algo.lr"].allows(True)


# --------------------------------------------------------------------------------------------- bad values
#: (command, bad override(s), the start of the one line after "error: "): the issue's three, one per kind
#: of range (seed, count, count >= 0, > 0, fraction, half-open, a choice of integers, any finite number, a
#: list element, a dict entry), NaN and inf, and the rules between keys
BAD = [
    (("rl", "train"), ["seed=99999999999999999999"],
     "seed must be in [0, 9223372036854775807] (a whole number), got 99999999999999999999"),
    (("rl", "train"), ["algo.frames_per_batch=7"],
     "algo.frames_per_batch=7 must be a multiple of algo.num_envs=6 (valid: 6, 12, 18, ...)"),
    (("eval",), ["eval.repeats=-1"], "eval.repeats must be >= 1 (a whole number), got -1"),
    (("rl", "train"), ["reward.c_f=nan"], "reward.c_f must be >= 0 (finite), got nan"),
    (("irl", "train"), ["irl.lr=inf"], "irl.lr must be > 0 (finite), got inf"),
    (("goed", "build"), ["goed.seed=-3"], "goed.seed must be in [0, 9223372036854775807]"),
    (("rl", "train"), ["algo.max_iterations=-1"], "algo.max_iterations must be >= 0 (a whole number), got -1"),
    (("sim",), ["env.control_dt=0"], "env.control_dt must be > 0 (finite), got 0"),
    (("rl", "train"), ["algo.gamma=1.5"], "algo.gamma must be in [0, 1] (finite), got 1.5"),
    (("goed", "build"), ["goed.val_fraction=1"], "goed.val_fraction must be in [0, 1) (finite), got 1"),
    (("irl", "train"), ["irl.workers=3"], "irl.workers must be 0 or 1, got 3"),
    (("rl", "train"), ["rl.constant_social=0.5"], "rl.constant_social must be in [-1, 0] (finite), got 0.5"),
    (("sim",), ["scene.start=[inf,0]"], "scene.start[0] must be in [-10000, 10000] (finite), got inf"),
    (("sim",), ["scene.goal=[0,1e308]"], "scene.goal[1] must be in [-10000, 10000] (finite), got 1e+308"),
    (("rl", "train"), ["algo.init_log_std=100"], "algo.init_log_std must be in [-20, 5] (finite), got 100"),
    (("rl", "train"), ["algo.hidden=[128,0]"], "algo.hidden[1] must be >= 1 (a whole number), got 0"),
    (("goed", "build"), ["data.dt.zara01=-0.4"], "data.dt.zara01 must be > 0 (finite), got -0.4"),
    (("eval",), ["+eval.sf_robot.k_goal=nan"], "eval.sf_robot.k_goal must be a finite number, got nan"),
    (("rl", "train"), ["robot.m_b=-inf"], "robot.m_b must be > 0 (finite), got -inf"),
    # rules between keys
    (("rl", "train"), ["rl.collector=multisync", "algo.frames_per_batch=302", "algo.num_envs=4"],
     ("algo.frames_per_batch=302 must be a multiple of 2 x 2 worker envs (rl.collector=multisync, "
      "algo.num_envs=4)")),
    (("rl", "train"), ["rl.collector=multisync", "seed=9223372036854775807"],
     "seed must be in [0, 9223372036854775] with rl.collector=multisync"),
    (("rl", "train"), ["algo.minibatches=1000"], "algo.minibatches=1000 must be <= algo.frames_per_batch=600"),
    (("sim",), ["crowd.v_init_min=1.8"], "crowd.v_init_min=1.8 must be <= crowd.v_init_max=1.7"),
    (("irl", "train"), ["irl.rl_minibatches=500", "irl.rl_steps=10", "irl.goed_envs=2", "irl.te_envs=3"],
     ("irl.rl_minibatches=500 must be <= the 70 frames of one IRL learner update (irl.rl_steps=10 x (2 GOED "
      "scenes x irl.goed_envs=2 + irl.te_envs=3))")),
    (("irl", "train"), ["irl.sampler_min_std=2"], "irl.sampler_min_std=2.0 must be <= irl.sampler_max_std=1.0"),
    (("irl", "train"), ["irl.bc_frames=0"], "irl.bc_frames must be >= 1 when irl.bc_rounds="),
    (("eval",), ["eval.figure_episode=3"], "eval.figure_episode=3 must be < eval.repeats=3"),
]


@pytest.mark.parametrize("command, bad, line", BAD, ids=[f"{' '.join(c)} {' '.join(b)}" for c, b, _ in BAD])
def test_bad_values_are_one_line_exit_2_and_write_nothing(tmp_path, command, bad, line):
    root = tmp_path / "proj"
    code, _, err = invoke_main(*command, "profile=quick", "reward.social=false", *bad, f"paths.root={root}",
                               "tracking.enabled=false")
    assert code == 2, err
    assert one_error_line(err).startswith(f"error: {line}"), err
    assert not root.exists() and not list(tmp_path.rglob("*"))  # nothing written, not even outputs/


def test_the_largest_seed_is_accepted():
    assert C.load_config(["profile=quick", f"seed={2**63 - 1}"]).seed == 2**63 - 1


# --------------------------------------------------------------------------------------------- trajectories
ZARA01 = DATA_SOURCE / SCENE_FILES["zara01"]


def _corrupt(dest: Path, kind: str) -> tuple[Path, int]:
    """A copy of zara01 with one bad row of ``kind`` (1e308 | nan | jump); returns (file, 1-based bad line)."""
    lines = ZARA01.read_text().splitlines()
    i = 40
    f = lines[i].split()
    if kind == "1e308":
        f[2] = "1e308"
    elif kind == "nan":
        f[3] = "nan"
    else:  # the pedestrian jumps 30 m between two frames 0.4 s apart
        f[2] = f"{float(f[2]) + 30:.2f}"
    lines[i] = "\t".join(f)
    path = dest / "crowds_zara01.txt"  # the name gives the sampling interval (0.4 s) to score and replay
    path.write_text("\n".join(lines) + "\n")
    return path, i + 1


BAD_ROWS = {"1e308": "x = 1e308 m is beyond the physical bound |x| <= 10000 m",
            "nan": "field 4 'nan' is not finite",
            "jump": "m/s is beyond the physical bound 15 m/s"}


@pytest.mark.parametrize("kind", sorted(BAD_ROWS))
def test_bad_trajectory_rows_name_file_and_line_in_the_reader(tmp_path, kind):
    path, line = _corrupt(tmp_path, kind)
    with pytest.raises(DataFormatError) as exc:
        read_trajectories(path, 0.4)
    msg = str(exc.value)
    assert "\n" not in msg and BAD_ROWS[kind] in msg
    assert msg.startswith(f"crowds_zara01.txt:{line}:") and exc.value.line == line, msg


def test_the_data_layer_goed_build_reads_refuses_a_bad_row(tmp_path):
    """``idc goed build`` and the replay crowd read the fetched copy through :func:`read_scene`."""
    root = tmp_path / "eth_ucy"
    (root / "zara01").mkdir(parents=True)
    bad, line = _corrupt(tmp_path, "jump")
    (root / SCENE_FILES["zara01"]).write_text(bad.read_text())
    with pytest.raises(DataFormatError, match=rf"^crowds_zara01\.txt:{line}: pedestrian \d+ moves"):
        read_scene(root, "zara01", 0.4)


def test_the_8_column_reader_bounds_speeds_before_interpolating(tmp_path):
    rows = [(f, 1, 0.5 * k, 1.0) for k, f in enumerate(range(0, 60, 6))]
    rows[5] = (rows[5][0], 1, 400.0, 1.0)  # 400 m in one 0.4 s step
    path = tmp_path / "obsmat.txt"
    path.write_text("".join(f"{f} {p} {x} 0 {y} 0 0 0\n" for f, p, x, y in rows))
    with pytest.raises(DataFormatError, match=r"^obsmat\.txt:6: pedestrian 1 moves 398 m in 0\.4 s from line 5"):
        read_trajectories(path, 0.4)


@pytest.mark.parametrize("kind", sorted(BAD_ROWS))
def test_irl_score_names_the_bad_row_and_writes_nothing(tmp_path, kind):
    path, line = _corrupt(tmp_path, kind)
    root = tmp_path / "proj"
    code, _, err = invoke_main("irl", "score", str(path), f"paths.root={root}", "tracking.enabled=false")
    assert code == 1, err
    msg = one_error_line(err)
    assert msg.startswith(f"error: crowds_zara01.txt:{line}: ") and BAD_ROWS[kind] in msg, msg
    assert not root.exists()


@pytest.mark.parametrize("kind", sorted(BAD_ROWS))
def test_eval_replay_names_the_bad_row_and_writes_nothing(tmp_path, kind):
    path, line = _corrupt(tmp_path, kind)
    root = tmp_path / "proj"
    code, _, err = invoke_main("eval", "--replay", str(path), "--policies", "goal_pd", "profile=quick",
                               f"paths.root={root}", "tracking.enabled=false")
    assert code == 1, err
    msg = one_error_line(err)
    assert msg.startswith(f"error: crowds_zara01.txt:{line}: ") and BAD_ROWS[kind] in msg, msg
    assert not root.exists()


def _speeds(df) -> np.ndarray:
    d = df.sort_values(["ped", "frame"], kind="stable")
    same = d["ped"].to_numpy()[1:] == d["ped"].to_numpy()[:-1]
    step = np.hypot(np.diff(d["x"].to_numpy()), np.diff(d["y"].to_numpy()))[same]
    return step / np.diff(d["t"].to_numpy())[same]


def test_every_real_file_passes_with_a_wide_margin(data_source):
    """The bounds sit far above the recorded data: at most 16 m from the origin, 6.5 m/s (eth read at the
    benchmark's 0.4 s per step instead of its physical 0.667 s)."""
    worst_xy, worst_v = 0.0, 0.0
    for name, rel in SCENE_FILES.items():
        for dt in {DEFAULT_DT[name], 0.4}:
            df = read_trajectories(data_source / rel, dt)
            worst_xy = max(worst_xy, float(np.abs(df[["x", "y"]].to_numpy()).max()))
            worst_v = max(worst_v, float(_speeds(df).max()))
    assert worst_xy < COORD_MAX / 100 and worst_v < SPEED_MAX / 2, (worst_xy, worst_v)
    original = data_source.parent / "eth_ucy_original"
    for scene in ("eth", "zara01", "zara02"):
        obsmat = original / scene / "obsmat.txt"
        if obsmat.exists():  # the 8-column originals, where shipped beside the 4-column files
            read_trajectories(obsmat, 0.4)


def test_troubleshooting_quotes_the_current_messages(tmp_path):
    """docs/TROUBLESHOOTING.md's examples of a bad seed, a broken rule between keys and bad trajectory rows
    are what the code says today."""
    text = (Path(__file__).resolve().parents[2] / "docs" / "TROUBLESHOOTING.md").read_text(encoding="utf-8")
    for ov in ("seed=99999999999999999999", "algo.frames_per_batch=7"):
        with pytest.raises(C.ConfigError) as exc:
            C.load_config(["profile=quick", ov])
        assert f"error: {exc.value}" in text
    for kind, name, dt in (("1e308", "zara01_far.txt", 0.4), ("jump", "zara01_jump.txt", 0.4)):
        lines = ZARA01.read_text().splitlines()
        f = lines[5 if kind == "1e308" else 9].split()
        f[2] = "1e308" if kind == "1e308" else f"{float(f[2]) + 30:.2f}"
        lines[5 if kind == "1e308" else 9] = "\t".join(f)
        path = tmp_path / name
        path.write_text("\n".join(lines) + "\n")
        with pytest.raises(DataFormatError) as exc:
            read_trajectories(path, dt)
        assert f"error: {exc.value}" in text


def test_a_section_composed_from_another_conf_file_is_checked_too(tmp_path, monkeypatch):
    """Sections of other scenes (eval scenes, env.train_scenes) come from their own file: its numbers follow
    the same declared rules, and the one line names the file."""
    import shutil

    for choice in C.group_choices("scene"):
        C.compose_section("scene", choice, C.SceneConfig)
    conf = tmp_path / "conf"
    shutil.copytree(C.CONF_DIR, conf)
    yaml = conf / "scene" / "corridor.yaml"
    yaml.write_text(yaml.read_text().replace("start: [1.0, 1.0]", "start: [1.0e5, 1.0]"))
    monkeypatch.setattr(C, "CONF_DIR", conf)
    with pytest.raises(C.ConfigError) as exc:
        C.compose_section("scene", "corridor", C.SceneConfig)
    assert str(exc.value) == ("conf/scene/corridor.yaml: scene.start[0] must be in [-10000, 10000] (finite), "
                              "got 100000.0")


def test_a_reward_with_a_nan_weight_is_one_line_in_irl_score(tmp_path):
    """A reward whose weights hold NaN would make every score NaN: the checkpoint reader refuses it first."""
    import torch

    from idc.models.reward_net import read_reward_checkpoint, save_reward

    shipped = Path(C.CONF_DIR).parent / "models" / "irl" / "eth" / "reward.pt"
    ck = read_reward_checkpoint(shipped)
    with torch.no_grad():
        next(iter(ck.net.parameters()))[0, 0] = float("nan")
    bad = save_reward(tmp_path / "reward.pt", ck.net, config=ck.config, extra=ck.extra)
    root = tmp_path / "proj"
    code, _, err = invoke_main("irl", "score", str(ZARA01), "--reward", str(bad), f"paths.root={root}",
                               "tracking.enabled=false")
    assert code == 2, err
    msg = one_error_line(err)
    assert msg.startswith(f"error: {bad}: reward checkpoint holds non-finite weights (net.g."), msg
    assert not root.exists()
