"""tools/policy_stall.py: outcomes and the standing-still share of a run's mean policy; one-line errors."""

from __future__ import annotations

import importlib.util

from idc.envs.observation import IDC_LAYOUT
from idc.models import policy as pol
from tests.conftest import REPO

spec = importlib.util.spec_from_file_location("policy_stall", REPO / "tools" / "policy_stall.py")
ps = importlib.util.module_from_spec(spec)
spec.loader.exec_module(ps)

SETTINGS = {"yaw_mode": "project", "decision_steps": 5, "control_dt": 0.02, "adm_decision_dt": 0.4,
            "guidance": "route", "increment_scale": 1.0}


def test_a_still_policy_is_reported_as_standing_still(tmp_path, capsys):
    actor = pol.make_actor(IDC_LAYOUT.dim, 4, head_gain=1e-9)  # mean increment ~0: the robot never moves
    pol.save_policy(tmp_path / "policy.pt", actor, pol.make_critic(IDC_LAYOUT.dim), layout=IDC_LAYOUT, mode="idc",
                    settings=SETTINGS)
    rc = ps.main([str(tmp_path), "--set", "experiment=a2c_scratch", "reward.social=false", f"paths.root={tmp_path}",
                  "env.t_max=3", "--envs", "4", "--from", "1", "--to", "2"])
    out = capsys.readouterr().out.splitlines()
    assert rc == 0
    assert out[0].endswith("goal 0, collision 0, timeout 4")
    assert "100% slower than 0.1 m/s" in out[1] and "median |F| 0.0 N" in out[1] and "R_f 0.00 x c_f" in out[1]


def test_a_folder_without_a_policy_is_one_line(tmp_path, capsys):
    assert ps.main([str(tmp_path), "--set", "reward.social=false", f"paths.root={tmp_path}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "neither policy.pt nor checkpoint.pt" in err[0]
