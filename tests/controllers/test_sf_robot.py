"""The social-force robot (idc/controllers/sf_robot.py) against the force law's closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from idc.controllers import sf_robot
from idc.sim.scene import make_box_scene

P = sf_robot.SFRobotParams()
BIG = make_box_scene(0.0, 0.0, 100.0, 100.0)


def _acc(pos, vel, ped_pos=None, ped_vel=None, scene=BIG, goal=(90.0, 50.0)):
    pos, vel = np.atleast_2d(pos).astype(float), np.atleast_2d(vel).astype(float)
    goal = np.atleast_2d(goal).astype(float)
    pp = np.zeros((1, 0, 2)) if ped_pos is None else np.asarray(ped_pos, float).reshape(1, -1, 2)
    pv = np.zeros_like(pp) if ped_vel is None else np.asarray(ped_vel, float).reshape(1, -1, 2)
    mask = np.ones(pp.shape[:2], bool)
    return sf_robot.sfm_acceleration(P, pos, vel, goal, goal, pp, pv, mask, scene, 0.36, 0.25)[0]


def test_free_space_relaxes_to_the_desired_velocity():
    a = _acc((50.0, 50.0), (0.2, 0.1))
    np.testing.assert_allclose(a, (np.array([P.v0, 0.0]) - [0.2, 0.1]) / P.tau, atol=1e-9)


def test_pedestrian_ahead_repels_more_than_behind():
    free = _acc((50.0, 50.0), (0.0, 0.0))
    ahead = _acc((50.0, 50.0), (0.0, 0.0), ped_pos=[(51.0, 50.0)]) - free
    behind = _acc((50.0, 50.0), (0.0, 0.0), ped_pos=[(49.0, 50.0)]) - free
    mag = P.A / P.mass * np.exp((0.61 - 1.0) / P.B)
    assert ahead == pytest.approx([-mag, 0.0], abs=1e-9)  # w = 1 straight ahead
    assert behind == pytest.approx([P.anisotropy * mag, 0.0], abs=1e-9)  # w = lambda behind


def test_wall_repels_and_masked_pedestrians_do_not():
    near = _acc((50.0, 0.5), (0.0, 0.0), goal=(90.0, 0.5))
    far = _acc((50.0, 50.0), (0.0, 0.0))
    assert near[1] - far[1] == pytest.approx(P.A / P.mass * np.exp((0.36 - 0.5) / P.B), rel=1e-6)
    pos, goal = np.array([[50.0, 50.0]]), np.array([[90.0, 50.0]])
    pp, pv = np.array([[[51.0, 50.0]]]), np.zeros((1, 1, 2))
    a = sf_robot.sfm_acceleration(P, pos, np.zeros((1, 2)), goal, goal, pp, pv, np.zeros((1, 1), bool), BIG,
                                  0.36, 0.25)
    np.testing.assert_allclose(a[0], far, atol=1e-12)


def test_arrival_slows_down():
    a = _acc((89.5, 50.0), (0.0, 0.0))
    assert a[0] == pytest.approx(P.kp * 0.5 / P.tau)


def test_unknown_parameter():
    with pytest.raises(KeyError, match="nope"):
        sf_robot.params_from_dict({"nope": 1.0})
    assert sf_robot.params_from_dict({"B": 0.3}).B == 0.3


def test_wrench_to_torques_is_the_pseudo_inverse_of_B():
    from idc.sim import fmwr

    rob = fmwr.FMWRParams()
    rng = np.random.default_rng(0)
    phi, w = rng.uniform(-3, 3, 7), rng.normal(size=(7, 3))
    expected = np.einsum("bij,bj->bi", np.linalg.pinv(fmwr.input_matrix(rob, phi)), w)
    np.testing.assert_allclose(sf_robot.wrench_to_torques(rob, phi, w), expected, rtol=1e-10, atol=1e-12)
