"""The compiled motion of a decision (idc.sim.motion): contacts found at the control step where they happen,
for both robot models, in an episode's first decision and a later one (the first decision after a reset has no
crowd update at its first control step). The episodes themselves are compared with 27a2fd9's in
test_golden.py."""

from __future__ import annotations

import numpy as np
import pytest

from idc.config import load_config
from idc.params import make_sim


def _sim(overrides, B, mode):
    cfg = load_config(["tracking.enabled=false", *overrides])
    sim = make_sim(cfg, batch_size=B, mode=mode, seed=3)
    sim.reset(seeds=list(range(100, 100 + B)))
    return sim


@pytest.mark.parametrize("decision", [0, 1])
def test_point_mass_wall_contact_in_the_first_control_step(decision):
    """Robots a fraction f of one control step's move from a wall, driving straight into it: each collides at
    the first control step (t advanced by one control step) and stops with its disc touching the wall."""
    sim = _sim(("robot=point_mass", "scene=corridor", "crowd=random_walk", "env.t_max=8"), 6, "adm")
    for _ in range(decision):
        sim.step(np.zeros((sim.B, 2)))
    (ax, ay), (bx, by) = sim.scene.walls[0]
    tangent = np.array([bx - ax, by - ay]) / np.hypot(bx - ax, by - ay)
    inward = np.array([-tangent[1], tangent[0]])  # counter-clockwise polygon: the interior is on the left
    frac = np.linspace(0.1, 0.9, sim.B)
    pos = (np.array([ax, ay]) + np.outer(np.linspace(0.3, 0.7, sim.B), [bx - ax, by - ay])
           + np.outer(sim.robot.radius + frac * sim.pm.v_max * sim.s.control_dt, inward))
    sim.q[:, :2] = pos
    t0 = sim.t.copy()
    out = sim.step(np.tile(-inward, (sim.B, 1)))
    np.testing.assert_array_equal(out["outcome"], 2)
    np.testing.assert_allclose(sim.t - t0, sim.s.control_dt, atol=1e-12)
    np.testing.assert_allclose(sim.scene.wall_distance(sim.q[:, :2]), sim.robot.radius, atol=1e-9)
