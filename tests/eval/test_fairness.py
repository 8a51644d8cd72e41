"""Fair episodes: nobody near the robot's start or goal at t = 0 and for the first second of crowd motion."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from idc.config import load_config
from idc.eval import conditions, fairness
from idc.stages.sections import eval_sections

BASE = ["tracking.enabled=false", "profile=quick"]


def test_blocked_sees_a_pedestrian_passing_between_two_updates():
    """Samples 1 m either side of the start, the segment between them passes through it."""
    pos = np.array([[[[-1.0, 0.0]], [[1.0, 0.0]]]])  # (B=1, T=2, n=1, 2)
    act = np.ones((1, 2, 1), dtype=bool)
    start, goal = np.zeros((1, 2)), np.array([[10.0, 0.0]])
    assert fairness.blocked(pos, act, start, goal, 0.5)[0] == 1
    assert fairness.blocked(pos, act, goal, start, 0.5)[0] == 2  # the same pedestrian at the goal
    assert fairness.blocked(pos, ~act, start, goal, 0.5)[0] == 0  # inactive: nobody there
    assert fairness.blocked(pos + [0.0, 0.6], act, start, goal, 0.5)[0] == 0


def _check_fair(cell, cfg):
    """Recompute the first second of every chosen episode's crowd in a fresh simulator (10 ms steps of the
    linear motion between updates) and check nobody is within the clearance of the start or goal."""
    n = len(cell.seeds)
    data = cell.replay_data(range(n))
    sim = conditions.make_sim(cell.cfg, n, "adm", data, cell.box)
    ids = np.arange(n)
    pos, act = fairness.crowd_future(sim, ids, cell.seeds, cfg.eval.fair_horizon,
                                     queue=ids if data is not None else None)
    c = conditions.clearance(cfg)
    for frac in np.linspace(0.0, 1.0, 6):
        p = pos[:, :-1] + frac * (pos[:, 1:] - pos[:, :-1])
        a = act[:, :-1] & act[:, 1:]
        for pt in (sim.start[ids], sim.goal[ids]):
            d = np.where(a, np.hypot(*(p - pt[:, None, None]).transpose(3, 0, 1, 2)), np.inf)
            assert d.min() > c
    return sim


_CFG = {}


def _base_cfg():
    if not _CFG:  # composed once: the scene and crowd are the composed ones, so cells need no compose
        _CFG["cfg"] = load_config([*BASE, "scene=corridor", "crowd=social_force", "eval.repeats=6",
                                   "eval.scenes=[corridor]", "eval.fair_margin=1.2"])
    return _CFG["cfg"]


@settings(max_examples=5, deadline=None)
@given(base=st.integers(0, 2**31 - 1), condition=st.sampled_from(["blind", "reactive"]))
def test_fair_seeds_keep_start_and_goal_clear(base, condition):
    """Property over eval.seed: every chosen crowd is fair (rechecked in a fresh simulator), the counts add
    up, and the choice is a function of the config (same seed, same episodes). The wide margin (2.01 m, the
    crowd spawns 1.5 m from start and goal) makes rejections common."""
    import dataclasses

    cfg = _base_cfg()
    cfg = dataclasses.replace(cfg, eval=dataclasses.replace(cfg.eval, seed=base))
    cell = conditions.simulated_cell(cfg, condition, "corridor", eval_sections(cfg))
    _check_fair(cell, cfg)
    k = cell.counts
    assert k.accepted == 6 and k.candidates == k.accepted + sum(k.rejected.values())
    again = conditions.simulated_cell(cfg, condition, "corridor", eval_sections(cfg))
    assert again.seeds == cell.seeds


def test_a_crowd_with_no_fair_start_is_a_one_line_error():
    cfg = load_config([*BASE, "eval.repeats=2", "eval.scenes=[corridor]", "scene=corridor",
                       "scene.n_pedestrians=60", "eval.fair_attempts=2", "eval.fair_margin=2.0"])
    with pytest.raises(fairness.UnfairError, match="blind/corridor: episode .* no fair start") as e:
        conditions.simulated_cell(cfg, "blind", "corridor", eval_sections(cfg))
    assert "\n" not in str(e.value)


def test_flow_axis_of_tracks_walking_along_x():
    import pandas as pd

    rows = [(f, p, x0 + s * f, 1.0 + 0.01 * p) for p, (x0, s) in enumerate([(0, 1), (10, -1), (2, 1)])
            for f in range(5)]
    tr = pd.DataFrame(rows, columns=["frame", "ped", "x", "y"])
    np.testing.assert_allclose(fairness.flow_axis(tr), [1.0, 0.0], atol=1e-9)
