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
    """Each choice that is not its group's default alone; the defaults named explicitly, all in one compose
    (each is a no-op, so together they must give the default config: a default that failed alone fails it)."""
    import yaml

    from idc.config import CONF_DIR, config_groups

    selected = {}
    for item in yaml.safe_load((CONF_DIR / "config.yaml").read_text())["defaults"]:
        if isinstance(item, dict):
            selected.update(item)
    defaults = [f"{g}={c}" for g in config_groups() for c in group_choices(g) if selected.get(g) == c]
    assert len(defaults) == sum(1 for c in selected.values() if c is not None)  # every default is a file
    assert to_dict(load_config(defaults)) == to_dict(load_config([])) and to_dict(load_config([]))["seed"] == 0
    for group in config_groups():
        for choice in group_choices(group):
            if selected.get(group) != choice:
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


# ------------------------------------------------------------------------------ named recipes (experiment=)
def _experiment_files():
    from idc.config import CONF_DIR

    return sorted((CONF_DIR / "experiment").glob("*.yaml"))


def test_every_recipe_is_global_and_labelled():
    files = _experiment_files()
    assert {"paper_a2c"} <= {p.stem for p in files}
    for p in files:
        lines = p.read_text(encoding="utf-8").splitlines()
        assert lines[0] == "# @package _global_", f"{p.name}: recipes write at the root"
        assert lines[1].startswith("# ") and len(lines[1]) > 20, f"{p.name}: the second line is its label"


def test_paper_a2c_is_the_papers_setting_and_the_command_line_wins():
    from idc.config import AlgoName, flatten

    cfg = load_config(["experiment=paper_a2c"])
    assert cfg.algo.name is AlgoName.a2c and cfg.reward.force is True and cfg.profile_name == "paper"
    assert cfg.algo.frames_per_batch == 3000 and cfg.algo.max_iterations == 2000
    assert to_dict(cfg) == to_dict(load_config(["algo=a2c", "profile=paper", "reward.force=true"]))
    quick = load_config(["experiment=paper_a2c", "profile=quick", "algo.lr=5e-4"])
    assert quick.profile_name == "quick" and quick.algo.max_iterations == 3 and quick.algo.lr == 5e-4
    changed = {k for k, v in flatten(to_dict(quick)).items() if flatten(to_dict(load_config(
        ["algo=a2c", "profile=quick", "algo.lr=5e-4"])))[k] != v}
    assert changed == set()


def test_each_shipped_models_command_has_a_recipe():
    """Every models/MANIFEST.json command has a recipe that composes to the very same config, key for key."""
    import json
    import shlex

    from idc.config import CONF_DIR, flatten

    manifest = json.loads((CONF_DIR.parent / "models" / "MANIFEST.json").read_text(encoding="utf-8"))
    recipes = {p.stem: flatten(to_dict(load_config([f"experiment={p.stem}"]))) for p in _experiment_files()}
    for entry in manifest["entries"]:
        overrides = [a for a in shlex.split(entry["command"]) if "=" in a]
        want = flatten(to_dict(load_config(overrides)))
        keys = [k for k in want if any(k == o.split("=")[0] or k.startswith(o.split("=")[0] + ".")
                                       for o in overrides)] + ["algo.name", "robot.kind", "scene.name"]
        match = [n for n, got in recipes.items() if all(got[k] == want[k] for k in keys)]
        assert match, f"no conf/experiment/ recipe sets what `{entry['command']}` sets ({entry['path']})"
        assert any(recipes[n] == want for n in match), f"{match} differ from `{entry['command']}`"


def test_unknown_recipe_is_a_one_line_error():
    with pytest.raises(ConfigError) as info:
        load_config(["experiment=a2c_paper"])
    msg = str(info.value)
    assert "unknown choice 'a2c_paper' for config group 'experiment' (valid: " in msg and "paper_a2c" in msg
    assert "\n" not in msg


def test_cli_passes_a_recipe_through_and_rejects_an_unknown_one():
    from typer.testing import CliRunner

    from idc.cli import app

    runner = CliRunner()
    shown = runner.invoke(app, ["config", "show", "experiment=paper_a2c", "profile=quick"])
    assert shown.exit_code == 0, shown.output
    assert "profile_name: quick" in shown.output and "name: a2c" in shown.output
    bad = runner.invoke(app, ["rl", "train", "experiment=nope"])  # idc.cli.main prints it as one line, exit 2
    assert isinstance(bad.exception, ConfigError) and bad.exception.exit_code == 2
    assert "unknown choice 'nope' for config group 'experiment'" in str(bad.exception)
    assert "\n" not in str(bad.exception)
