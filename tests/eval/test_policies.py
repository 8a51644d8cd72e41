"""Policy specs: unknown names, missing or unfitting learned policy files give one-line errors."""

from __future__ import annotations

import numpy as np
import pytest

from idc.config import load_config
from idc.envs.observation import ADM_LAYOUT, IDC_LAYOUT
from idc.errors import ConfigError, IdcError
from idc.eval import policies, runner
from idc.stages.sections import eval_scene_config

BASE = ["tracking.enabled=false", "profile=quick"]


def test_missing_policy_file_names_it(tmp_path):
    missing = tmp_path / "rl" / "idc_sran" / "policy.pt"
    cfg = load_config([*BASE, "eval.policies=[idc_sran,goal_pd]", f"eval.policy_paths.idc_sran={missing}"])
    with pytest.raises(policies.PolicyFileError) as exc:
        policies.resolve_specs(cfg)
    msg = str(exc.value)
    assert isinstance(exc.value, IdcError)
    assert "idc_sran" in msg and str(missing) in msg and "\n" not in msg


def test_unreadable_policy_file_names_it(tmp_path):
    bad = tmp_path / "policy.pt"
    bad.write_bytes(b"this is not a checkpoint")
    cfg = load_config([*BASE, "eval.policies=[adm_rl]", f"eval.policy_paths.adm_rl={bad}"])
    with pytest.raises(policies.PolicyFileError) as exc:
        policies.resolve_specs(cfg)
    assert str(bad) in str(exc.value) and "\n" not in str(exc.value)


def test_unknown_policy_and_duplicates():
    with pytest.raises(ConfigError, match="unknown policy 'nope'.*goal_pd"):
        policies.resolve_specs(load_config([*BASE, "eval.policies=[nope]"]))
    with pytest.raises(ConfigError, match="more than once"):
        policies.resolve_specs(load_config([*BASE, "eval.policies=[goal_pd,goal_pd]"]))
    with pytest.raises(ConfigError, match="eval.sf_robot"):
        policies.resolve_specs(load_config([*BASE, "eval.policies=[social_force]", "+eval.sf_robot.nope=1"]))


class _FakeLoaded:
    """Stands in for idc.models.policy.LoadedPolicy (mode, layout, settings, act)."""

    def __init__(self, mode, layout, act_dim, settings=None):
        self.mode, self.layout, self.settings, self.act_dim = mode, layout, settings or {}, act_dim

    def act(self, obs):
        return np.zeros((obs.shape[0], self.act_dim), dtype=np.float32)


def _sim(mode, tmp_path):
    cfg = load_config([*BASE, "scene=corridor"])
    job = runner.ChunkJob(eval_scene_config(cfg, "corridor"), "corridor",
                          policies.PolicySpec("x", "goal_pd", mode), (0,), (1,), 1)
    return runner.build_sim(job, 1)[0]


def test_mismatched_policy_is_an_error_naming_the_file(tmp_path):
    path = str(tmp_path / "adm_rl.pt")
    # an ADM (24-D) actor offered the 30-D FMWR state
    pol = policies.Learned("adm_rl", path, loaded=_FakeLoaded("idc", ADM_LAYOUT, 4))
    with pytest.raises(policies.PolicyFileError, match="adm_rl.*adm_rl.pt.*does not fit"):
        pol.check(_sim("idc", tmp_path))
    # right layout, wrong action size
    pol = policies.Learned("idc_sran", path, loaded=_FakeLoaded("idc", IDC_LAYOUT, 2))
    with pytest.raises(policies.PolicyFileError, match=r"idc_sran.*shape \(2,\).*needs \(4,\)"):
        pol.check(_sim("idc", tmp_path))
    ok = policies.Learned("idc_sran", path, loaded=_FakeLoaded("idc", IDC_LAYOUT, 4))
    ok.check(_sim("idc", tmp_path))
    sim = _sim("idc", tmp_path)
    sim.reset(np.arange(1), seeds=[3])
    assert ok.act(sim, sim.observe()).shape == (1, 4)


def test_policy_settings_reach_the_env():
    cfg = load_config([*BASE])
    out = policies.apply_settings(cfg, {"yaw_mode": "observe", "env.decision_steps": 5, "mode": "idc"})
    assert out.env.yaw_mode.value == "observe" and out.env.decision_steps == 5
    assert cfg.env.decision_steps == 1  # the original is untouched


# ------------------------------------------------------------------------------------------ real checkpoints
SETTINGS = {"yaw_mode": "project", "decision_steps": 1, "control_dt": 0.02, "adm_decision_dt": 0.4,
            "guidance": "goal"}


def save_untrained(path, mode: str, settings=None, layout=None):
    """An untrained but real policy checkpoint (idc.models.policy format)."""
    from idc.models.policy import make_actor, make_critic, save_policy

    layout = layout or (IDC_LAYOUT if mode == "idc" else ADM_LAYOUT)
    act_dim = 4 if mode == "idc" else 2
    actor, critic = make_actor(layout.dim, act_dim), make_critic(layout.dim)
    return save_policy(path, actor, critic, layout=layout, mode=mode, settings=settings or SETTINGS)


def test_real_checkpoint_runs_and_a_mismatched_one_is_named(tmp_path):
    good = save_untrained(tmp_path / "idc_sran.pt", "idc")
    cfg = load_config([*BASE, "eval.scenes=[corridor]", "eval.repeats=2", "eval.batch_size=2", "env.t_max=2.0",
                       "eval.policies=[idc_sran]", f"eval.policy_paths.idc_sran={good}"])
    specs = policies.resolve_specs(cfg)
    assert specs[0].mode == "idc" and specs[0].settings["yaw_mode"] == "project"
    jobs = runner.plan_jobs(cfg, {"corridor": eval_scene_config(cfg, "corridor")}, specs)
    rows = [r.row for j in jobs for r in runner.run_chunk(j)]
    assert len(rows) == 2 and all(r["policy"] == "idc_sran" and r["decision_ms"] > 0 for r in rows)
    # a checkpoint whose settings ask for the 33-D heading state but whose actor reads the 30-D one
    bad = save_untrained(tmp_path / "idc.pt", "idc", settings={**SETTINGS, "yaw_mode": "observe"})
    cfg = load_config([*BASE, "eval.scenes=[corridor]", "eval.repeats=1", "eval.policies=[idc]",
                       f"eval.policy_paths.idc={bad}"])
    specs = policies.resolve_specs(cfg)
    scfgs = {"corridor": eval_scene_config(cfg, "corridor")}
    with pytest.raises(policies.PolicyFileError, match=r"policy 'idc' \(.*idc\.pt\) does not fit"):
        runner.check_learned(scfgs, specs)  # the stage's up-front check
    with pytest.raises(policies.PolicyFileError, match="does not fit"):
        runner.run_chunk(runner.plan_jobs(cfg, scfgs, specs)[0])  # and a worker's
