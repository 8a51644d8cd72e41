"""The task layer: outcome codes, termination, start/goal sampling."""

from __future__ import annotations

import numpy as np
import pytest

from idc.envs import task
from idc.envs.task import Outcome
from idc.sim.scene import make_box_scene


def test_outcome_codes_are_the_stored_values():
    assert [int(o) for o in Outcome] == [0, 1, 2, 3]
    assert [o.label for o in Outcome.finished()] == ["goal", "collision", "timeout"]
    assert Outcome.label_of(np.int8(2)) == "collision"
    assert Outcome.label_of(3.0) == "timeout"  # the packed log stores it as a float
    with pytest.raises(ValueError):
        Outcome.label_of(4)


def test_terminate_classifies_each_step_once():
    run = np.array([True, True, True, True, False])
    collided = np.array([True, False, False, False, True])
    reached = np.array([False, True, False, False, False])
    timeout = np.array([False, False, True, False, True])
    outcome = np.zeros(5, np.int8)
    outcome[4] = Outcome.GOAL  # finished earlier: left alone
    term, trunc = task.terminate(run, collided, reached, timeout, outcome)
    assert term.tolist() == [True, True, False, False, False]
    assert trunc.tolist() == [False, False, True, False, False]
    assert outcome.tolist() == [Outcome.COLLISION, Outcome.GOAL, Outcome.TIMEOUT, Outcome.RUNNING, Outcome.GOAL]


def test_goal_and_timeout_flags():
    pos = np.array([[0.0, 0.0], [1.0, 0.0]])
    goal = np.array([[0.3, 0.0], [0.0, 0.0]])
    assert task.goal_reached(pos, goal, 0.3).tolist() == [True, False]
    assert task.timed_out(np.array([89.9999999999, 89.9]), np.array([90.0, 90.0])).tolist() == [True, False]


def test_sample_tasks_seeded_and_far_enough():
    scene = make_box_scene(0.0, 0.0, 10.0, 10.0, name="box")
    start, goal = np.zeros((3, 2)), np.zeros((3, 2))

    def draw(seed):
        rngs = [np.random.default_rng([seed, i]) for i in range(3)]
        task.sample_tasks(scene, rngs, np.arange(3), start, goal, mode="random", fixed_start=(0, 0),
                          fixed_goal=(0, 0), min_distance=6.0, margin=0.5)
        return start.copy(), goal.copy()

    a, b = draw(1)
    assert np.all(np.hypot(*(a - b).T) >= 6.0)
    assert np.all((a > 0.5) & (a < 9.5)) and np.all((b > 0.5) & (b < 9.5))
    a2, b2 = draw(1)
    assert np.array_equal(a, a2) and np.array_equal(b, b2)
    task.sample_tasks(scene, [None] * 3, np.array([1]), start, goal, mode="fixed", fixed_start=(1.0, 2.0),
                      fixed_goal=(8.0, 9.0), min_distance=6.0, margin=0.5)
    assert start[1].tolist() == [1.0, 2.0] and goal[1].tolist() == [8.0, 9.0]
    with pytest.raises(RuntimeError, match="min_task_distance"):
        task.sample_tasks(scene, [np.random.default_rng(0)], np.array([0]), start, goal, mode="random",
                          fixed_start=(0, 0), fixed_goal=(0, 0), min_distance=50.0, margin=0.5)
