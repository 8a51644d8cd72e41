"""Bad simulator parameters are refused when the parameter object is built, with one line naming the parameter
(idc.errors.ParameterError, exit code 2 at the CLI, nothing written)."""

from __future__ import annotations

import sys

import pytest

from idc.envs.nav_core import NavSettings
from idc.errors import ParameterError
from idc.sim.crowd import RandomWalkParams, SFMParams
from idc.sim.fmwr import FMWRParams
from idc.sim.point_mass import PointMassParams


@pytest.mark.parametrize("make, names", [
    (lambda: FMWRParams(m_b=0.0), "FMWRParams.m_b"),
    (lambda: FMWRParams(m_b=-30.0), "FMWRParams.m_b"),
    (lambda: FMWRParams(radius=-0.1), "FMWRParams.radius"),
    (lambda: FMWRParams(delta_m_b=-40.0), "delta_m_b"),
    (lambda: PointMassParams(radius=-0.36), "PointMassParams.radius"),
    (lambda: SFMParams(mass=0.0), "SFMParams.mass"),
    (lambda: SFMParams(radius=0.0), "SFMParams.radius"),
    (lambda: SFMParams(substeps=0), "SFMParams.substeps"),
    (lambda: RandomWalkParams(radius=-0.25), "RandomWalkParams.radius"),
    (lambda: NavSettings(control_dt=0.0), "NavSettings.control_dt"),
    (lambda: NavSettings(mode="adm", control_dt=0.5, ped_dt=1.0), "longer than the decision step"),
    (lambda: NavSettings(control_dt=0.1), "longer than the pedestrian update"),
    (lambda: NavSettings(decision_steps=0), "NavSettings.decision_steps"),
])
def test_bad_parameters_fail_at_construction(make, names):
    with pytest.raises(ParameterError) as exc:
        make()
    msg = str(exc.value)
    assert names in msg and "\n" not in msg


def test_defaults_are_valid():
    FMWRParams(), PointMassParams(), SFMParams(), RandomWalkParams(), NavSettings(), NavSettings(mode="adm")


@pytest.mark.parametrize("override, names", [
    ("robot.m_b=-1", "robot.m_b must be > 0"),  # caught by the config's value rules, before the simulator
    ("env.control_dt=0.5", "longer than the pedestrian update"),
])
def test_cli_prints_one_line_and_exits_2(override, names, tmp_path, monkeypatch, capsys):
    from idc import cli

    monkeypatch.setattr(sys, "argv", ["idc", "sim", override, f"paths.root={tmp_path}", "tracking.enabled=false"])
    with pytest.raises(SystemExit) as exc:
        cli.main()
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and names in err and "\n" not in err and "Traceback" not in err
    assert not any(tmp_path.iterdir())  # nothing written
