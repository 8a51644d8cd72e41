"""The navigation task: start and goal sampling, termination, and episode outcomes (no physics, no config).

:class:`Outcome` is the one definition of the episode outcome codes. It is an :class:`enum.IntEnum`, so the
int8 ``NavSim.outcome`` array, the ``outcome`` column of the packed torchrl ``log`` tensor and any stored
value keep the codes 0 running, 1 goal, 2 collision, 3 time-out; code compares against ``Outcome.GOAL``
etc., never against the literals, and turns a code into its name with :meth:`Outcome.label_of`.

Termination (MODEL.md Eqs. 22–23, §11.1): a step that collides ends the episode with ``COLLISION``; one that
reaches the goal (‖p − p_g‖ ≤ ε_g) without colliding ends it with ``GOAL`` (both are terminations); an episode
whose clock reaches its time-out without either is truncated with ``TIMEOUT``.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence

import numpy as np

__all__ = ["Outcome", "goal_reached", "sample_tasks", "terminate", "timed_out"]


class Outcome(enum.IntEnum):
    """Episode outcome codes (stored as int8; the values are part of the saved data)."""

    RUNNING = 0
    GOAL = 1
    COLLISION = 2
    TIMEOUT = 3

    @property
    def label(self) -> str:
        """The name used in tables and metrics: ``running``, ``goal``, ``collision``, ``timeout``."""
        return self.name.lower()

    @classmethod
    def label_of(cls, code) -> str:
        """The label of a stored code (an int, numpy integer or float from a packed log)."""
        return cls(int(code)).label

    @classmethod
    def finished(cls) -> tuple[Outcome, ...]:
        """The outcomes of a finished episode, in code order."""
        return cls.GOAL, cls.COLLISION, cls.TIMEOUT


def sample_tasks(scene, rngs: Sequence[np.random.Generator], ids: np.ndarray, start: np.ndarray,
                 goal: np.ndarray, *, mode: str, fixed_start, fixed_goal, min_distance: float,
                 margin: float) -> None:
    """Write a start and a goal for each env in ``ids`` into the (B, 2) arrays ``start`` and ``goal``.

    ``mode="fixed"``: ``fixed_start`` and ``fixed_goal`` (no random draw). ``mode="random"``: two points of the
    scene's free space at least ``margin`` (m) from the walls, drawn from env i's generator ``rngs[i]`` until
    they are ``min_distance`` (m) apart (at most 1000 tries; then a RuntimeError).
    """
    for i in ids:
        if mode == "fixed":
            start[i], goal[i] = fixed_start, fixed_goal
            continue
        rng = rngs[i]
        for _ in range(1000):
            a, b = scene.sample_free(rng, 2, margin)
            if np.hypot(*(a - b)) >= min_distance:
                break
        else:
            raise RuntimeError("could not sample a start/goal pair; lower env.min_task_distance")
        start[i], goal[i] = a, b


def goal_reached(pos: np.ndarray, goal: np.ndarray, eps: float) -> np.ndarray:
    """(B,) bool: ‖p − p_g‖ ≤ ``eps`` (Eq. 23); ``pos`` and ``goal`` (B, 2) in m."""
    return np.hypot(*(goal - pos).T) <= eps


def timed_out(t: np.ndarray, t_max: np.ndarray) -> np.ndarray:
    """(B,) bool: the episode clock ``t`` has reached its time-out ``t_max`` (s), to 1 ns."""
    return t >= t_max - 1e-9


def terminate(run: np.ndarray, collided: np.ndarray, reached: np.ndarray, timeout: np.ndarray,
              outcome: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Classify one step of the envs ``run`` (B,) bool that were still running.

    ``reached`` and ``timeout`` must already exclude a collision (and ``timeout`` a goal): a step is one of
    collision, goal, time-out or none. Writes the finished envs' :class:`Outcome` into ``outcome`` (B,) in
    place and returns ``(terminated, truncated)`` (B,) bool: collisions and goals terminate, time-outs
    truncate.
    """
    terminated = run & (collided | reached)
    truncated = run & timeout
    outcome[run & reached] = Outcome.GOAL
    outcome[run & collided] = Outcome.COLLISION
    outcome[truncated] = Outcome.TIMEOUT
    return terminated, truncated
