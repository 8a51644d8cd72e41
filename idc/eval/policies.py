"""Policies the evaluator can drive: two scripted baselines and the learned policies (MODEL.md §11.1).

A policy follows the small :class:`Policy` protocol:

* ``name`` — the label in every table and figure (``idc_sran``, ``goal_pd``, ...);
* ``mode`` — ``"idc"`` (FMWR, incremental torques (B, 4)) or ``"adm"`` (point mass, velocities (B, 2));
* ``settings`` — env settings the policy needs, as ``{EnvConfig field: value}`` (e.g. ``yaw_mode``,
  ``decision_steps``); the runner applies them to ``cfg.env`` before building the simulator;
* ``reset(env_ids)`` — called when those envs start an episode;
* ``act(sim, obs) -> actions`` — ``sim`` is the :class:`idc.envs.nav_core.NavSim` (or a one-env view of it,
  :class:`idc.eval.runner.EnvView`), ``obs`` its normalised state (B, obs_dim). Actions must be a function of
  (sim, obs) alone between resets: the runner times single-env decisions on views with the same call.

Implementations:

* :class:`GoalPD` — the goal-seeking PD torque controller (point mass: P velocity controller) of
  :mod:`idc.controllers.goal_pd`; reads the true state.
* :class:`SocialForceRobot` — a robot that moves like a pedestrian (:mod:`idc.controllers.sf_robot`).
* :class:`Orca` — optimal reciprocal collision avoidance (:mod:`idc.controllers.orca`): ``orca`` on the robot of
  ``robot`` (the FMWR through a velocity-tracking torque controller), ``orca_pm`` on the point mass.
* :class:`Learned` — a trained actor from ``outputs/rl/<run>/policy.pt`` through
  ``idc.models.policy.load_policy(path)``, evaluated with its mean action.

:func:`resolve_specs` turns ``eval.policies`` into picklable :class:`PolicySpec` and checks every learned
file up front (missing or unreadable: one-line :class:`PolicyFileError` naming the policy and file), so no
output is written before all policies are known to load. :func:`make_policy` builds a policy from its spec
inside a worker process.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from idc.errors import ConfigError, IdcError

SCRIPTED = ("goal_pd", "social_force", "orca", "orca_pm")


class PolicyFileError(IdcError):
    """A learned policy file is missing, unreadable or does not fit the environment."""


@runtime_checkable
class Policy(Protocol):
    name: str
    mode: str
    settings: dict[str, Any]

    def reset(self, env_ids: np.ndarray) -> None: ...

    def act(self, sim, obs: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class PolicySpec:
    """What a worker needs to rebuild a policy: its name, kind (scripted name or ``learned``), file and
    parameters (plain values, picklable)."""

    name: str
    kind: str
    mode: str
    path: str | None = None
    params: dict[str, Any] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)


# ------------------------------------------------------------------------------------------ scripted
class GoalPD:
    """Goal-seeking PD torque controller (FMWR) or P velocity controller (point mass); no avoidance."""

    def __init__(self, name: str = "goal_pd", mode: str = "idc", kp: float = 2.0, kv: float = 2.0,
                 v_pref: float = 1.2):
        self.name, self.mode, self.settings = name, mode, {}
        self.kp, self.kv, self.v_pref = kp, kv, v_pref

    def reset(self, env_ids) -> None:
        return None

    def act(self, sim, obs):
        from idc.controllers import goal_pd

        if self.mode == "idc":
            return goal_pd.goal_pd_torque(sim, self.kp, self.kv, self.v_pref)
        return goal_pd.goal_p_velocity(sim, self.kp, self.v_pref)


class SocialForceRobot:
    """The robot as a social-force agent (MODEL.md §10.2 force law, :mod:`idc.controllers.sf_robot`)."""

    def __init__(self, name: str = "social_force", mode: str = "idc", **params: float):
        from idc.controllers import sf_robot

        self.name, self.mode, self.settings = name, mode, {}
        try:
            self.p = sf_robot.params_from_dict(params)
        except KeyError as exc:
            raise ConfigError(f"eval.sf_robot: {exc.args[0]}") from None

    def reset(self, env_ids) -> None:
        return None

    def act(self, sim, obs):
        from idc.controllers import sf_robot

        if self.mode == "idc":
            return sf_robot.torque_increments(self.p, sim)
        return sf_robot.velocity_commands(self.p, sim)


class Orca:
    """ORCA (:mod:`idc.controllers.orca`): the point mass commands the ORCA velocity; the FMWR tracks it with the
    velocity-tracking torque controller."""

    def __init__(self, name: str = "orca", mode: str = "idc", **params: float):
        from idc.controllers import orca

        self.name, self.mode, self.settings = name, mode, {}
        self.p = orca.params_from_dict(params)

    def reset(self, env_ids) -> None:
        return None

    def act(self, sim, obs):
        from idc.controllers import orca

        v = orca.desired_velocities(self.p, sim)
        if self.mode == "idc":
            return orca.velocity_torque(sim, v, self.p.kv, self.p.k_omega)
        return np.clip(v / sim.pm.v_max, -1.0, 1.0)


# ------------------------------------------------------------------------------------------ learned
def _load(name: str, path: str):
    """``idc.models.policy.load_policy(path)`` with every failure as a one-line error naming the file."""
    p = Path(path)
    if not p.is_file():
        raise PolicyFileError(
            f"policy '{name}': file '{path}' not found (train it with `idc rl train`, set "
            f"eval.policy_paths.{name}, or pick others with --policies, e.g. {','.join(SCRIPTED)})")
    try:
        from idc.models.policy import load_policy
    except ImportError as exc:
        raise PolicyFileError(f"policy '{name}': cannot load '{path}': {exc}") from None
    try:
        return load_policy(str(p))
    except IdcError as exc:  # an idc.checkpoint.CheckpointError: keep its exit code (2 for a bad file)
        msg = " ".join(str(exc).split())
        err = PolicyFileError(msg if str(path) in msg else f"policy '{name}' ({path}): {msg}")
        err.exit_code = exc.exit_code
        raise err from None
    except Exception as exc:  # noqa: BLE001 - any unreadable checkpoint is a user-facing error
        msg = " ".join(str(exc).split())[:300]
        raise PolicyFileError(f"policy '{name}': cannot load '{path}': {type(exc).__name__}: {msg}") from None


class Learned:
    """A trained actor, evaluated with its mean action (``LoadedPolicy.act``)."""

    def __init__(self, name: str, path: str, loaded=None):
        self.name, self.path = name, path
        self.loaded = _load(name, path) if loaded is None else loaded
        self.mode = str(self.loaded.mode)
        self.settings = dict(getattr(self.loaded, "settings", None) or {})

    def check(self, sim) -> None:
        """Raise :class:`PolicyFileError` unless the policy's state layout and action size fit ``sim``."""
        layout = getattr(self.loaded, "layout", None)
        try:
            if layout is not None:
                sim.layout.check_compatible(layout)
        except ValueError as exc:
            raise PolicyFileError(f"policy '{self.name}' ({self.path}) does not fit the {self.mode} env: "
                                  f"{' '.join(str(exc).split())}") from None
        probe = np.asarray(self.loaded.act(np.zeros((1, sim.obs_dim), dtype=np.float32)))
        if probe.shape != (1, sim.act_dim):
            raise PolicyFileError(f"policy '{self.name}' ({self.path}) gives actions of shape "
                                  f"{probe.shape[1:]}, the {self.mode} env needs ({sim.act_dim},)")

    def reset(self, env_ids) -> None:
        return None

    def act(self, sim, obs):
        return np.asarray(self.loaded.act(np.asarray(obs, dtype=np.float32)), dtype=np.float64)


# ------------------------------------------------------------------------------------------ specs
def resolve_specs(cfg) -> list[PolicySpec]:
    """``eval.policies`` → specs, loading every learned file once to check it (fail before any output)."""
    e = cfg.eval
    if not e.policies:
        raise ConfigError("eval.policies is empty")
    dup = sorted({p for p in e.policies if list(e.policies).count(p) > 1})
    if dup:
        raise ConfigError(f"eval.policies names {dup} more than once")
    robot_mode = "adm" if cfg.robot.kind.value == "point_mass" else "idc"
    specs = []
    for name in e.policies:
        if name == "goal_pd":
            specs.append(PolicySpec(name, "goal_pd", robot_mode,
                                    params={"kp": cfg.sim.kp, "kv": cfg.sim.kv, "v_pref": cfg.sim.v_pref}))
        elif name == "social_force":
            params = {"v0": cfg.sim.v_pref, **dict(e.sf_robot)}
            SocialForceRobot(name, robot_mode, **params)  # validates the parameter names
            specs.append(PolicySpec(name, "social_force", robot_mode, params=params))
        elif name in ("orca", "orca_pm"):
            params = {"v_pref": cfg.sim.v_pref, **dict(e.orca)}
            mode = "adm" if name == "orca_pm" else robot_mode
            Orca(name, mode, **params)  # validates the parameter names
            specs.append(PolicySpec(name, "orca", mode, params=params))
        elif name in e.policy_paths:
            from idc import shipped

            path = str(shipped.fallback(cfg, e.policy_paths[name], f"policy '{name}'"))
            pol = Learned(name, path)
            specs.append(PolicySpec(name, "learned", pol.mode, path=path, settings=pol.settings))
        else:
            known = sorted(set(SCRIPTED) | set(e.policy_paths))
            raise ConfigError(f"unknown policy '{name}' in eval.policies (known: {', '.join(known)}; a learned "
                              f"policy needs a file in eval.policy_paths)")
    return specs


def make_policy(spec: PolicySpec):
    if spec.kind == "goal_pd":
        return GoalPD(spec.name, spec.mode, **spec.params)
    if spec.kind == "social_force":
        return SocialForceRobot(spec.name, spec.mode, **spec.params)
    if spec.kind == "orca":
        return Orca(spec.name, spec.mode, **spec.params)
    if spec.kind == "learned":
        return Learned(spec.name, spec.path)
    raise ValueError(f"unknown policy kind {spec.kind!r}")


def apply_settings(cfg, settings: dict[str, Any]):
    """A copy of ``cfg`` whose ``env`` section has the policy's settings (keys ``x`` or ``env.x``)."""
    if not settings:
        return cfg
    env = cfg.env
    names = {f.name for f in dataclasses.fields(env)}
    changes = {}
    for key, val in settings.items():
        k = key.removeprefix("env.")
        if k not in names:
            continue  # settings for other sections (e.g. the mode) are handled by the runner
        cur = getattr(env, k)
        changes[k] = type(cur)(val) if isinstance(cur, enum.Enum) else val
    return dataclasses.replace(cfg, env=dataclasses.replace(env, **changes))
