"""Config composition: defaults, overrides, and one-line errors for every kind of bad override."""

from __future__ import annotations

import pytest

from idc.config import ConfigError, RobotKind, YawMode, group_choices, load_config, to_dict


def test_defaults_compose_to_typed_config():
    cfg = load_config([])
    assert cfg.scene.name == "eth" and cfg.scene.n_pedestrians == 15
    assert cfg.env.yaw_mode is YawMode.project
    assert cfg.robot.kind is RobotKind.fmwr
    assert cfg.paths.outputs.endswith("outputs")
    assert cfg.data.dt["eth"] == pytest.approx(0.4 * 10 / 6)


def test_overrides_and_group_choice():
    cfg = load_config(["scene=corridor", "reward.force=false", "robot=point_mass", "env.decision_steps=5"])
    assert cfg.scene.name == "corridor" and cfg.scene.n_pedestrians == 10
    assert cfg.reward.force is False
    assert cfg.robot.kind is RobotKind.point_mass and cfg.robot.tau_max == 2.0
    assert cfg.env.decision_steps == 5


def test_profile_applies_last():
    assert load_config(["profile=quick"]).sim.episodes == 1
    assert load_config(["profile=quick", "sim.episodes=3"]).sim.episodes == 3


@pytest.mark.parametrize(
    "override, fragment",
    [
        ("scene=nowhere", "unknown choice 'nowhere' for config group 'scene' (valid: corridor, eth"),
        ("env.yaw_mod=none", "unknown config key 'env.yaw_mod' (did you mean env.yaw_mode"),
        ("nosuch.key=1", "unknown config key 'nosuch.key'"),
        ("seed=abc", "invalid value for 'seed'"),
        ("env.yaw_mode=spin", "expected one of [project, penalty, observe, none]"),
        ("env.batch_size=0", "env.batch_size must be >= 1"),
        ("scene", "is not of the form key=value"),
    ],
)
def test_bad_overrides_are_one_line_config_errors(override, fragment):
    with pytest.raises(ConfigError) as info:
        load_config([override])
    msg = str(info.value)
    assert fragment in msg
    assert "\n" not in msg


def test_every_group_choice_composes():
    from idc.config import config_groups

    for group in config_groups():
        for choice in group_choices(group):
            cfg = load_config([f"{group}={choice}"])
            assert to_dict(cfg)["seed"] == 0


def test_loaded_configs_are_cached_per_caller_copies(monkeypatch):
    a = load_config(["profile=quick", "seed=11"])
    a.irl.rounds = 999  # a caller editing its Config changes no other caller's
    b = load_config(["profile=quick", "seed=11"])
    assert b.irl.rounds == 3 and b is not a and b.irl is not a.irl
    monkeypatch.setenv("IDC_DATA_SOURCE", "/somewhere/else")  # an environment variable the config reads
    assert load_config(["profile=quick", "seed=11"]).data.source == "/somewhere/else"


def test_an_edited_config_file_is_seen_by_the_next_load(monkeypatch, tmp_path):
    import shutil

    from idc import config

    conf = tmp_path / "conf"
    shutil.copytree(config.CONF_DIR, conf)
    monkeypatch.setattr(config, "CONF_DIR", conf)
    assert load_config(["seed=12"]).irl.collision_penalty == 10.0
    text = (conf / "irl" / "default.yaml").read_text()
    (conf / "irl" / "default.yaml").write_text(text.replace("collision_penalty: 10.0 ", "collision_penalty: 9.0 "))
    assert load_config(["seed=12"]).irl.collision_penalty == 9.0


def test_the_cache_key_names_every_environment_variable_the_config_reads():
    import re

    from idc import config

    read = {m for p in config.CONF_DIR.rglob("*.yaml") for m in re.findall(r"\$\{oc\.env:(\w+)", p.read_text())}
    assert read == set(config._ENV_READ)
