"""The oracle on hand-built crowds (a wall it must wait for, a gap it must use) and ORCA's known answers."""

from __future__ import annotations

import numpy as np
import pytest

from idc.controllers import oracle, orca
from idc.sim.scene import make_box_scene

R_ROBOT, R_PED, EPS = 0.36, 0.25, 0.3
P = oracle.OracleParams(a_max=2.0)
DT = 0.05


def _wall(ys, x=10.0, T=400, until=None):
    """Pedestrians standing at (x, y) for y in ys, present for t < until (always if None)."""
    pos = np.zeros((T, len(ys), 2))
    pos[..., 0], pos[..., 1] = x, np.asarray(ys)[None]
    act = np.ones((T, len(ys)), dtype=bool)
    if until is not None:
        act[round(until / DT):] = False
    return pos, act


def _plan(pos, act, goal=(18.0, 3.0), t_max=19.0):
    scene = make_box_scene(0.0, 0.0, 20.0, 6.0)
    return oracle.plan(scene, (2.0, 3.0), goal, pos, act, DT, t_max, R_ROBOT, R_PED, EPS, P)


def test_oracle_free_run_takes_the_time_of_the_limits():
    pos, act = _wall([], T=400)
    t = _plan(pos, act)
    # 15.7 m at 1.5 m/s after accelerating at <= 2 m/s^2: at least 15.7/1.5 + 1.5/(2*2) s
    assert 15.7 / 1.5 + 0.375 - 0.05 <= t <= 15.7 / 1.5 + 1.5


def test_oracle_waits_for_a_wall_of_people():
    ys = np.arange(0.2, 6.0, 0.4)  # no gap a 0.72 m robot fits through
    pos, act = _wall(ys, until=8.0)
    t = _plan(pos, act)
    assert np.isfinite(t)
    # it cannot be past the wall before 8 s: 8 s + the rest of the way at 1.5 m/s
    assert t >= 8.0 + (18.0 - EPS - (10.0 + R_ROBOT + R_PED)) / 1.5 - 0.05
    pos, act = _wall(ys, until=None)  # the wall never goes: unsolvable
    assert np.isnan(_plan(pos, act))


@pytest.mark.parametrize("gap, solvable", [(1.6, True), (1.1, False)])
def test_oracle_uses_a_gap_only_if_the_robot_fits(gap, solvable):
    """A wall with one gap between centres at y = 1 ± gap/2: the robot needs centre gap > 2 (r_R + r_P)."""
    ys = np.r_[np.arange(1.0 - gap / 2, -0.3, -0.4), np.arange(1.0 + gap / 2, 6.3, 0.4)]
    pos, act = _wall(ys)
    t = _plan(pos, act, goal=(18.0, 5.0))
    assert np.isfinite(t) == solvable


def test_fmwr_acceleration_limit():
    from idc.config import load_config
    from idc.params import fmwr_params

    a = oracle.fmwr_accel_limit(fmwr_params(load_config([])))
    # 4 wheels of tau_max / r over m_bar in the best direction, the diagonal worst: 2 sqrt(2) tau_max / (r m_bar)
    rob = fmwr_params(load_config([]))
    assert a == pytest.approx(2 * np.sqrt(2) * rob.tau_max / (rob.r * rob.m_bar), rel=2e-3)


# ------------------------------------------------------------------------------------------ ORCA
def _run(pos, vel, goals, radii, steps, **kw):
    traj = [pos.copy()]
    for _ in range(steps):
        pos, vel = orca.step_agents(pos, vel, radii, goals, 1.0, 0.1, **kw)
        traj.append(pos.copy())
    return np.stack(traj)


def test_orca_head_on_pair_passes_without_collision():
    pos = np.array([[-5.0, 0.05], [5.0, -0.05]])
    goals = np.array([[5.0, 0.05], [-5.0, -0.05]])
    tr = _run(pos, np.zeros((2, 2)), goals, [0.3, 0.3], 300)
    gap = np.hypot(*(tr[:, 0] - tr[:, 1]).T)
    assert gap.min() >= 0.6 - 1e-6
    np.testing.assert_allclose(tr[-1], goals, atol=0.05)
    assert tr[:, 0, 1].max() > 0.3  # they side-step, not pass through


def test_orca_symmetric_crossing_stays_symmetric():
    pos = np.array([[-5.0, 0.0], [0.0, -5.0]])
    goals = np.array([[5.0, 0.0], [0.0, 5.0]])
    tr = _run(pos, np.zeros((2, 2)), goals, [0.3, 0.3], 200)
    # mirror symmetry about y = x: agent 1 is agent 0 with x and y swapped
    np.testing.assert_allclose(tr[:, 1], tr[:, 0, ::-1], atol=1e-9)
    assert np.hypot(*(tr[:, 0] - tr[:, 1]).T).min() >= 0.6 - 1e-6


def test_orca_avoids_a_static_obstacle_and_walls():
    pos = np.array([[-5.0, 0.1]])
    tr = _run(pos, np.zeros((1, 2)), np.array([[5.0, 0.0]]), [0.3], 300, static=[[0.0, 0.0, 1.0]])
    assert np.hypot(*tr[:, 0].T).min() >= 1.3 - 1e-6
    np.testing.assert_allclose(tr[-1, 0], [5.0, 0.0], atol=0.05)
    walls = np.array([[[-10.0, 1.0], [10.0, 1.0]], [[10.0, -1.0], [-10.0, -1.0]]])
    tr = _run(np.array([[-5.0, 0.5]]), np.zeros((1, 2)), np.array([[5.0, 3.0]]), [0.3], 200, walls=walls)
    assert tr[:, 0, 1].max() <= 1.0 - 0.3 + 1e-6  # never closer than its radius to the wall at y = 1


def test_orca_parameters_are_checked():
    from idc.errors import ConfigError

    with pytest.raises(ConfigError, match="unknown ORCA parameter"):
        orca.params_from_dict({"horizon": 2.0})
