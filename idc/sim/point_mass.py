"""ADM-RL baseline robot: a holonomic point mass with velocity actions and no dynamics (MODEL.md §5.2).

The action a ∈ [-1, 1]² is the (longitudinal, lateral) velocity command as a fraction of v_max per axis;
the velocity changes stepwise at each decision and is held for the decision period (A40). With the
heading fixed at phi = 0, longitudinal/lateral coincide with world X/Y (A9). Batched over ``...``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idc.errors import require

__all__ = ["PointMassParams", "step", "velocity_from_action"]


@dataclass(frozen=True)
class PointMassParams:
    """Constants of the ADM-RL point mass (MODEL.md §5.2, §11.2). SI units."""

    v_max: float = 1.5  # m/s, per-axis speed limit [P]
    radius: float = 0.36  # m, collision disc r_R (same as the FMWR)
    decision_period: float = 0.4  # s, Δt_A [P]

    def __post_init__(self) -> None:
        for name in ("v_max", "decision_period"):
            require(getattr(self, name) > 0, f"PointMassParams.{name} must be > 0, got {getattr(self, name)}")
        require(self.radius >= 0, f"PointMassParams.radius must be >= 0, got {self.radius}")


def velocity_from_action(params: PointMassParams, action):
    """Velocity (..., 2) [m/s] = v_max · clip(action, -1, 1) for an action (..., 2) (§5.2)."""
    return params.v_max * np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)


def step(params: PointMassParams, pos, action, dt: float | None = None):
    """One decision: p_{k+1} = p_k + v_k dt with v_k from the action (§5.2).

    pos (..., 2) [m] and action (..., 2) broadcast; dt [s] defaults to ``params.decision_period``.
    Returns (new position, velocity held over the step), each (..., 2).
    """
    dt = params.decision_period if dt is None else dt
    vel = velocity_from_action(params, action)
    return np.asarray(pos, dtype=np.float64) + vel * dt, vel
