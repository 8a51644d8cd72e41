"""The point mass's fast motion path (``NavSim._move_adm``) against the reference control-step loop
(``NavSim._move_control_steps``): the same episodes, to the bit, in every crowd kind, with wall contacts,
pedestrian contacts, goals and time-outs among them. The ZARA replay case is in ``test_replay.py`` (it needs the
fetched data)."""

from __future__ import annotations

import numpy as np
import pytest

from idc.config import load_config
from idc.params import make_sim


def _pair(overrides, B, seed=3):
    cfg = load_config(["tracking.enabled=false", "robot=point_mass", *overrides])
    sims = []
    for fast in (False, True):
        sim = make_sim(cfg, batch_size=B, mode="adm", seed=seed)
        sim.fast_adm = fast
        sim.reset(seeds=list(range(100, 100 + B)))
        sims.append(sim)
    return sims


def _run_both(sims, steps, scale, seed=0):
    rng = np.random.default_rng(seed)
    B = sims[0].B
    ends = np.zeros(4, dtype=int)
    for _ in range(steps):
        a = rng.uniform(-1, 1, (B, 2)) * scale
        ref, fast = (s.step(a) for s in sims)
        for key in ("obs", "reward", "outcome", "terminated", "truncated"):
            assert np.array_equal(ref[key], fast[key]), key
        for key, v in ref["log"].items():
            assert np.array_equal(v, fast["log"][key]), key
        for name in ("q", "qd", "t", "ped_t", "ped_prev"):
            assert np.array_equal(getattr(sims[0], name), getattr(sims[1], name)), name
        assert np.array_equal(sims[0].crowd.pos, sims[1].crowd.pos)
        assert np.array_equal(sims[0].crowd.vel, sims[1].crowd.vel)
        np.add.at(ends, ref["outcome"][ref["terminated"] | ref["truncated"]], 1)
        for s in sims:
            if s.done.any():
                s.reset(np.flatnonzero(s.done))
    return ends


@pytest.mark.parametrize("overrides, scale", [
    # random walk with respawns that avoid the robot (the crowd then depends on the robot's position)
    (("scene=eth", "crowd=random_walk", "robot.radius=0.0", "env.t_max=6"), 1.0),
    # social-force walkers that see the robot, in the corridor, with a body radius
    (("scene=corridor", "crowd=social_force", "env.t_max=8"), 0.6),
])
def test_fast_path_repeats_the_reference_loop(overrides, scale):
    sims = _pair(overrides, B=12)
    ends = _run_both(sims, steps=120, scale=scale)
    assert ends[2] > 0 and ends[3] > 0  # collisions and time-outs were both exercised


@pytest.mark.parametrize("decision", [0, 1])  # the first decision after a reset has no crowd update at its
def test_a_wall_contact_in_the_first_control_step_is_where_the_loop_finds_it(decision):  # first control step
    """Robots a fraction of one control step's move from a wall, driving into it: the contact (and where the
    robot stops) is the reference loop's, in an episode's first decision and in a later one."""
    sims = _pair(("scene=corridor", "crowd=random_walk", "env.t_max=8"), B=6)
    for _ in range(decision):
        for s in sims:
            s.step(np.zeros((s.B, 2)))
    scene, ref = sims[0].scene, sims[0]
    (ax, ay), (bx, by) = scene.walls[0]
    tangent = np.array([bx - ax, by - ay]) / np.hypot(bx - ax, by - ay)
    inward = np.array([-tangent[1], tangent[0]])  # counter-clockwise polygon: the interior is on the left
    v = ref.pm.v_max
    frac = np.linspace(0.1, 0.9, ref.B)  # of one control step's move
    pos = (np.array([ax, ay]) + np.outer(np.linspace(0.3, 0.7, ref.B), [bx - ax, by - ay])
           + np.outer(ref.robot.radius + frac * v * ref.s.control_dt, inward))
    for s in sims:
        s.q[:, :2] = pos
    out = [s.step(np.tile(-inward, (s.B, 1))) for s in sims]
    assert (out[0]["outcome"] == 2).all()  # every robot hit the wall
    assert np.array_equal(out[0]["obs"], out[1]["obs"])
    for name in ("q", "t", "ped_t"):
        assert np.array_equal(getattr(sims[0], name), getattr(sims[1], name)), name
    assert np.array_equal(sims[0].crowd.pos, sims[1].crowd.pos)
