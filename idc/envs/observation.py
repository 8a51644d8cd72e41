"""State vectors: the 24-D social feature map σ and the 30-D / 24-D / 33-D policy states.

Pure numpy, batched over a leading axis M (M agents, or M time steps of one agent). No config objects,
no global state. References are to ``shared/design/MODEL.md``.

* :func:`social_features` is σ of MODEL.md §5.3 in metres and m/s (raw, not normalised). It is computed
  for ZARA pedestrians (GOED, §8.6) and for the robot (reward R_θ, §8.7) by the same code.
* :func:`robot_state` is the normalised IDC-SRAN state of §5.1 (30-D), or the labelled 33-D deviation of
  A8 with (cos φ, sin φ, ω) appended; :func:`adm_state` is the ADM-RL state s_{1:24} of §5.2.
* Every state function takes an optional ``neighbours`` (M, 4) index array from :func:`nearest_k`, so a
  caller that already sorted the neighbours (the env does, once per step) does not sort them again.
* The block "4 nearest others, sorted by centre distance, relative position + absolute velocity" is built by
  one private function, :func:`_neighbour_block`, for both σ and the policy states, so the robot and the
  pedestrians are described identically.

Normalisation (§5.1, [P]); every column is ``clip(raw / scale, lo, hi)``:

==========================  ========  =============  =========================================
quantity                    scale     clip           note
==========================  ========  =============  =========================================
absolute position x, y      W, H      none           scene size per axis (policy state only)
goal vector, neighbour Δp   10 m      [−1, 1]        "relative distances"
boundary distances d±X,±Y   10 m      [0, 1]         distances are ≥ 0; beyond 10 m saturates
velocities (own, others)    1.5 m/s   none           not clipped: a 2 m/s walker reads 1.33
torques τ1..τ4              τ_max     none           already saturated at ±τ_max by the model
cos φ, sin φ                1         none           heading extension (A8)
ω                           π rad/s   none           heading extension, [P] scale
==========================  ========  =============  =========================================

Padding (§5.1): missing neighbour slots get relative position (7.07, 7.07) m (10 m away) and zero velocity,
so a padded slot reads (0.707, 0.707, 0, 0) after normalisation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

N_NEIGHBOURS = 4
PAD_REL_POS = (7.07, 7.07)  # m, MODEL.md §5.1 padding: a phantom pedestrian 10 m away, at rest
DIST_SCALE = 10.0  # m, relative distances and boundary distances
VEL_SCALE = 1.5  # m/s
OMEGA_SCALE = float(np.pi)  # rad/s, heading extension [P]
#: a GOED episode's id is ``scene code * EPISODE_STRIDE + pedestrian id`` (idc.data.goed), unique over scenes;
#: the replay crowd (idc.envs.replay) labels its walkers the same way, so it is defined here, below both
EPISODE_STRIDE = 1_000_000


# ----------------------------------------------------------------------------------------------- layouts
@dataclass(frozen=True)
class FeatureLayout:
    """Names and normalisation of the columns of a feature vector; a saved model stores and compares it.

    Column j is normalised as ``clip(raw_j / scales[j], lows[j], highs[j])``; ``scales[j] == 0`` marks a
    column whose scale is supplied at call time (absolute position ÷ scene size, torque ÷ τ_max).
    ``version`` names the definition; change it whenever the meaning of a column changes.
    """

    version: str
    names: tuple[str, ...]
    scales: tuple[float, ...]
    lows: tuple[float, ...]
    highs: tuple[float, ...]

    def __post_init__(self) -> None:
        n = len(self.names)
        if not (len(self.scales) == len(self.lows) == len(self.highs) == n):
            raise ValueError(f"layout {self.version}: names/scales/lows/highs lengths differ")
        if len(set(self.names)) != n:
            raise ValueError(f"layout {self.version}: duplicate column names")

    @property
    def dim(self) -> int:
        return len(self.names)

    def to_dict(self) -> dict:
        """Plain-python form for a checkpoint (strict JSON: an unbounded clip limit is ``None``)."""
        def finite(v: tuple[float, ...]) -> list[float | None]:
            return [float(x) if np.isfinite(x) else None for x in v]
        return {"version": self.version, "names": list(self.names), "scales": list(self.scales),
                "lows": finite(self.lows), "highs": finite(self.highs)}

    @classmethod
    def from_dict(cls, d: dict) -> FeatureLayout:
        """Inverse of :meth:`to_dict`."""
        lows = tuple(-np.inf if v is None else float(v) for v in d["lows"])
        highs = tuple(np.inf if v is None else float(v) for v in d["highs"])
        return cls(str(d["version"]), tuple(d["names"]), tuple(float(v) for v in d["scales"]), lows, highs)

    def check_compatible(self, other: FeatureLayout | dict) -> None:
        """Raise ``ValueError`` (one line) unless ``other`` describes exactly the same columns."""
        if isinstance(other, dict):
            other = FeatureLayout.from_dict(other)
        if other == self:
            return
        if other.dim != self.dim:
            raise ValueError(f"feature layout mismatch: saved {other.version} has {other.dim} columns, "
                             f"code {self.version} has {self.dim}")
        for j, fields in enumerate(zip(self.names, self.scales, self.lows, self.highs,
                                       other.names, other.scales, other.lows, other.highs)):
            if fields[:4] != fields[4:]:
                raise ValueError(f"feature layout mismatch at column {j}: saved {other.version} "
                                 f"{fields[4:]}, code {self.version} {fields[:4]}")
        raise ValueError(f"feature layout mismatch: saved version {other.version!r}, code {self.version!r}")


def _neighbour_columns() -> list[tuple[str, float, float, float]]:
    cols = []
    for i in range(1, N_NEIGHBOURS + 1):
        cols += [(f"ped{i}_dx", DIST_SCALE, -1.0, 1.0), (f"ped{i}_dy", DIST_SCALE, -1.0, 1.0),
                 (f"ped{i}_vx", VEL_SCALE, -np.inf, np.inf), (f"ped{i}_vy", VEL_SCALE, -np.inf, np.inf)]
    return cols


_GOAL = [("goal_dx", DIST_SCALE, -1.0, 1.0), ("goal_dy", DIST_SCALE, -1.0, 1.0)]
_BOUNDARY = [(n, DIST_SCALE, 0.0, 1.0) for n in ("d_pos_x", "d_neg_x", "d_pos_y", "d_neg_y")]
_OWN_VEL = [("vx", VEL_SCALE, -np.inf, np.inf), ("vy", VEL_SCALE, -np.inf, np.inf)]
_POS = [("x", 0.0, -np.inf, np.inf), ("y", 0.0, -np.inf, np.inf)]  # ÷ scene size, given at call time
_TORQUE = [(f"tau{i}", 0.0, -np.inf, np.inf) for i in range(1, 5)]  # ÷ τ_max, given at call time
_HEADING = [("cos_phi", 1.0, -np.inf, np.inf), ("sin_phi", 1.0, -np.inf, np.inf),
            ("omega", OMEGA_SCALE, -np.inf, np.inf)]


def _layout(version: str, cols: list[tuple[str, float, float, float]]) -> FeatureLayout:
    return FeatureLayout(version, tuple(c[0] for c in cols), tuple(float(c[1]) for c in cols),
                         tuple(float(c[2]) for c in cols), tuple(float(c[3]) for c in cols))


#: σ of §5.3 (24 columns): goal vector, 4 boundary distances, 4 × (Δx, Δy, vx, vy), own velocity.
SOCIAL_LAYOUT = _layout("social-24-v1", _GOAL + _BOUNDARY + _neighbour_columns() + _OWN_VEL)
#: σ with one step of memory (26 columns, issue 22): :data:`SOCIAL_LAYOUT` + the own velocity one expert step
#: (Δt_E = 0.4 s) earlier, v_prev = v − Δt_E · dv/dt (:func:`social_memory_features`). The input of the learned
#: reward since layout v2; :data:`SOCIAL_LAYOUT` stays loadable (older rewards read 24 columns).
SOCIAL_MEMORY_LAYOUT = _layout("social-26-mem-v2", _GOAL + _BOUNDARY + _neighbour_columns() + _OWN_VEL
                               + [("prev_vx", VEL_SCALE, -np.inf, np.inf), ("prev_vy", VEL_SCALE, -np.inf, np.inf)])
#: the reward-net input layouts by version (a saved reward names one of them)
REWARD_LAYOUTS = {lay.version: lay for lay in (SOCIAL_LAYOUT, SOCIAL_MEMORY_LAYOUT)}
#: IDC-SRAN state of §5.1 (30 columns).
IDC_LAYOUT = _layout("idc-30-v1", _POS + _GOAL + _BOUNDARY + _neighbour_columns() + _TORQUE + _OWN_VEL)
#: ADM-RL state of §5.2: the first 24 columns of IDC_LAYOUT.
ADM_LAYOUT = _layout("adm-24-v1", _POS + _GOAL + _BOUNDARY + _neighbour_columns())
#: A8 deviation: IDC_LAYOUT + (cos φ, sin φ, ω), 33 columns.
IDC_HEADING_LAYOUT = _layout("idc-heading-33-v1", _POS + _GOAL + _BOUNDARY + _neighbour_columns()
                             + _TORQUE + _OWN_VEL + _HEADING)


# ------------------------------------------------------------------------------------------- validation
def policy_layout(mode: str, yaw_mode: str = "project") -> FeatureLayout:
    """The policy state's layout of a simulator: ``mode`` adm → :data:`ADM_LAYOUT`; idc →
    :data:`IDC_HEADING_LAYOUT` with ``yaw_mode="observe"``, else :data:`IDC_LAYOUT`."""
    if mode == "adm":
        return ADM_LAYOUT
    if mode != "idc":
        raise ValueError(f"unknown mode {mode!r}; choose 'idc' or 'adm'")
    return IDC_HEADING_LAYOUT if yaw_mode == "observe" else IDC_LAYOUT


def _arr(name: str, a, shape_tail: tuple[int, ...], m: int | None = None) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 1 + len(shape_tail) or any(s is not None and a.shape[1 + i] != s
                                            for i, s in enumerate(shape_tail)):
        raise ValueError(f"{name}: expected shape (M, {', '.join(map(str, shape_tail))}), got {a.shape}")
    if m is not None and a.shape[0] != m:
        raise ValueError(f"{name}: batch size {a.shape[0]} != {m}")
    return a


def _others(others_pos, others_vel, others_mask, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    op = np.asarray(others_pos, dtype=np.float64)
    if op.ndim != 3 or op.shape[0] != m or op.shape[2] != 2:
        raise ValueError(f"others_pos: expected shape ({m}, K, 2), got {op.shape}")
    ov = _arr("others_vel", others_vel, (op.shape[1], 2), m)
    mask = np.asarray(others_mask)
    if mask.dtype != bool or mask.shape != op.shape[:2]:
        raise ValueError(f"others_mask: expected bool array of shape {op.shape[:2]}, "
                         f"got {mask.dtype} {mask.shape}")
    return op, ov, mask


# ------------------------------------------------------------------------------------------- neighbours
def nearest_k(pos, others_pos, others_mask, k: int = N_NEIGHBOURS) -> tuple[np.ndarray, np.ndarray]:
    """The k nearest valid others of each agent, by centre distance.

    Args:
        pos: (M, 2) m. others_pos: (M, K, 2) m. others_mask: (M, K) bool, True where slot is a real agent.
    Returns:
        ``(idx, dist)``, both (M, k): indices into the K axis, nearest first (ties: lower index first), and
        centre distances in m. Missing slots (fewer than k valid others) have ``idx == -1`` and
        ``dist == inf``.
    """
    pos = _arr("pos", pos, (2,))
    m = pos.shape[0]
    op = np.asarray(others_pos, dtype=np.float64)
    if op.ndim != 3 or op.shape[0] != m or op.shape[2] != 2:
        raise ValueError(f"others_pos: expected shape ({m}, K, 2), got {op.shape}")
    mask = np.asarray(others_mask, dtype=bool)
    if mask.shape != op.shape[:2]:
        raise ValueError(f"others_mask: expected shape {op.shape[:2]}, got {mask.shape}")
    if k < 0:
        raise ValueError(f"k must be >= 0, got {k}")
    idx, dist = np.empty((m, k), dtype=np.int64), np.empty((m, k))
    _nearest_rows(pos, np.ascontiguousarray(op), np.ascontiguousarray(mask), idx, dist, np.empty(op.shape[1]),
                  np.empty(op.shape[1], dtype=np.int64))
    return idx, dist


@njit(cache=True)
def _nearest_rows(pos, op, mask, idx, dist, d, order):
    """:func:`nearest_k` per row: centre distances (masked slots inf), a stable insertion sort (NaN last, as
    ``np.argsort(kind="stable")``), the first k; slots beyond K are inf; non-finite distances get index −1."""
    K, k = op.shape[1], idx.shape[1]
    for m in range(pos.shape[0]):
        for j in range(K):
            d[j] = math.hypot(op[m, j, 0] - pos[m, 0], op[m, j, 1] - pos[m, 1]) if mask[m, j] else math.inf
            order[j] = j
            i = j
            while i > 0 and (not math.isnan(d[j])) and (math.isnan(d[order[i - 1]]) or d[j] < d[order[i - 1]]):
                order[i] = order[i - 1]
                i -= 1
            order[i] = j
        for i in range(k):
            if i < K:
                dist[m, i] = d[order[i]]
                idx[m, i] = order[i] if math.isfinite(dist[m, i]) else -1
            else:
                dist[m, i], idx[m, i] = math.inf, -1


def _neighbour_block(pos: np.ndarray, others_pos: np.ndarray, others_vel: np.ndarray,
                     others_mask: np.ndarray, neighbours: np.ndarray | None = None) -> np.ndarray:
    """(M, 16) raw block: for the 4 nearest others, (x_i − x, y_i − y, ẋ_i, ẏ_i) in m and m/s, padded.

    The one implementation shared by :func:`social_features` and :func:`robot_state` (MODEL.md §5.1
    rows 9–24 and §5.3). Inputs are already validated arrays.
    """
    m = pos.shape[0]
    idx = nearest_k(pos, others_pos, others_mask, N_NEIGHBOURS)[0] if neighbours is None else neighbours
    valid = idx >= 0
    safe = np.where(valid, idx, 0)
    rows = np.arange(m)[:, None]
    block = np.empty((m, N_NEIGHBOURS, 4))
    if others_pos.shape[1] > 0:
        block[..., 0:2] = others_pos[rows, safe] - pos[:, None, :]
        block[..., 2:4] = others_vel[rows, safe]
    block[~valid, 0:2] = PAD_REL_POS
    block[~valid, 2:4] = 0.0
    return block.reshape(m, 4 * N_NEIGHBOURS)


# ------------------------------------------------------------------------------------ social features
def social_features(pos, vel, goal, boundary, others_pos, others_vel, others_mask,
                    neighbours: np.ndarray | None = None) -> np.ndarray:
    """Raw social feature map σ of MODEL.md §5.3, (M, 24), columns as :data:`SOCIAL_LAYOUT`.

    Args:
        pos, vel, goal: (M, 2) position [m], velocity [m/s] and goal [m] of each agent (world frame).
        boundary: (M, 4) distances [m] to the first boundary along +X, −X, +Y, −Y.
        others_pos, others_vel: (M, K, 2) positions [m] and absolute velocities [m/s] of candidate
            neighbours (K may be 0); the agent itself must not be among its valid others.
        others_mask: (M, K) bool, True for real neighbours; masked slots are ignored (may be NaN).
    Returns:
        (M, 24): g − p (2), d₊X, d₋X, d₊Y, d₋Y (4), 4 × (Δx, Δy, vx, vy) nearest first (16), v (2).
    """
    pos = _arr("pos", pos, (2,))
    m = pos.shape[0]
    vel = _arr("vel", vel, (2,), m)
    goal = _arr("goal", goal, (2,), m)
    boundary = _arr("boundary", boundary, (4,), m)
    op, ov, mask = _others(others_pos, others_vel, others_mask, m)
    return np.concatenate([goal - pos, boundary, _neighbour_block(pos, op, ov, mask, neighbours), vel], axis=1)


def _normalise(raw: np.ndarray, layout: FeatureLayout,
               runtime_scales: np.ndarray | None = None) -> np.ndarray:
    scales = np.array(layout.scales)
    if runtime_scales is not None:
        scales = np.broadcast_to(scales, raw.shape).copy()
        zero = np.array(layout.scales) == 0.0
        scales[:, zero] = runtime_scales
    return np.clip(raw / scales, np.array(layout.lows), np.array(layout.highs))


def normalise_social(features) -> np.ndarray:
    """Normalise raw σ (M, 24) by :data:`SOCIAL_LAYOUT` (§5.1 scalings, see the module table)."""
    f = _arr("features", features, (SOCIAL_LAYOUT.dim,))
    return _normalise(f, SOCIAL_LAYOUT)


def social_memory_features(social, prev_vel) -> np.ndarray:
    """Raw σ with memory (M, 26), :data:`SOCIAL_MEMORY_LAYOUT`: raw σ (M, 24) and the own velocity one
    expert step earlier ``prev_vel`` (M, 2) [m/s]. A GOED transition t → t+1 has v_prev = v_t exactly; a
    simulator stepping at Δt ≠ Δt_E passes v − Δt_E · (Δv/Δt) (its last acceleration held for 0.4 s)."""
    f = _arr("social", social, (SOCIAL_LAYOUT.dim,))
    return np.concatenate([f, _arr("prev_vel", prev_vel, (2,), f.shape[0])], axis=1)


def reward_input_layout(memory: bool) -> FeatureLayout:
    """The reward net's input layout: :data:`SOCIAL_MEMORY_LAYOUT` with ``memory``, else :data:`SOCIAL_LAYOUT`."""
    return SOCIAL_MEMORY_LAYOUT if memory else SOCIAL_LAYOUT


def reward_layout_named(version: str, names) -> FeatureLayout:
    """The :data:`REWARD_LAYOUTS` entry a saved reward names; ``ValueError`` (one line) for any other."""
    lay = REWARD_LAYOUTS.get(str(version))
    if lay is None or list(lay.names) != [str(n) for n in names]:
        raise ValueError(f"feature layout {version!r} is none of {', '.join(sorted(REWARD_LAYOUTS))}")
    return lay


def normalise_reward_input(features, layout: FeatureLayout) -> np.ndarray:
    """Normalise raw reward inputs (M, layout.dim) by ``layout`` (:data:`SOCIAL_LAYOUT` or
    :data:`SOCIAL_MEMORY_LAYOUT`, the same §5.1 scalings)."""
    f = _arr("features", features, (layout.dim,))
    return _normalise(f, layout)


# ------------------------------------------------------------------------------------------ robot state
def _scene_scale(scene_size, m: int) -> np.ndarray:
    """(M, 2) per-axis scene size from a scalar, a (2,) pair (W, H) or an (M, 2) array [m]."""
    s = np.asarray(scene_size, dtype=np.float64)
    s = _arr("scene_size", s, (2,), m) if s.ndim == 2 else np.broadcast_to(s, (m, 2))
    if not np.all(s > 0):
        raise ValueError(f"scene_size must be positive, got {scene_size}")
    return s


def robot_state(pos, vel, goal, boundary, ped_pos, ped_vel, ped_mask, torques, scene_size, tau_max,
                phi=None, omega=None, neighbours: np.ndarray | None = None) -> np.ndarray:
    """Normalised IDC-SRAN state of MODEL.md §5.1, (M, 30); with ``phi`` and ``omega`` the 33-D A8 variant.

    Args:
        pos, vel, goal: (M, 2) robot position [m], world-frame velocity [m/s] (= body v_x, v_y while
            φ ≡ 0, A9) and goal [m].
        boundary: (M, 4) ray-cast distances [m] along +X, −X, +Y, −Y.
        ped_pos, ped_vel: (M, K, 2) pedestrian positions [m] and absolute velocities [m/s]; ped_mask (M, K).
        torques: (M, 4) actual wheel torques [N·m] (FL, FR, RL, RR).
        scene_size: (2,), scalar or (M, 2): scene width W and height H [m] (positions ÷ scene size).
        tau_max: absolute torque limit [N·m].
        phi, omega: optional (M,) heading [rad] and yaw rate [rad/s]; both or neither.
    Returns:
        (M, 30) in :data:`IDC_LAYOUT` order, or (M, 33) in :data:`IDC_HEADING_LAYOUT` order.
    """
    pos = _arr("pos", pos, (2,))
    m = pos.shape[0]
    vel = _arr("vel", vel, (2,), m)
    goal = _arr("goal", goal, (2,), m)
    boundary = _arr("boundary", boundary, (4,), m)
    torques = _arr("torques", torques, (4,), m)
    op, ov, mask = _others(ped_pos, ped_vel, ped_mask, m)
    if not tau_max > 0:
        raise ValueError(f"tau_max must be positive, got {tau_max}")
    if (phi is None) != (omega is None):
        raise ValueError("phi and omega must be given together (33-D heading extension) or not at all")
    cols = [pos, goal - pos, boundary, _neighbour_block(pos, op, ov, mask, neighbours), torques, vel]
    layout = IDC_LAYOUT
    if phi is not None:
        phi = np.asarray(phi, dtype=np.float64).reshape(m)
        omega = np.asarray(omega, dtype=np.float64).reshape(m)
        cols.append(np.stack([np.cos(phi), np.sin(phi), omega], axis=1))
        layout = IDC_HEADING_LAYOUT
    raw = np.concatenate(cols, axis=1)
    runtime = np.concatenate([_scene_scale(scene_size, m), np.full((m, 4), float(tau_max))], axis=1)
    return _normalise(raw, layout, runtime)


def adm_state(pos, goal, boundary, ped_pos, ped_vel, ped_mask, scene_size,
              neighbours: np.ndarray | None = None) -> np.ndarray:
    """Normalised ADM-RL state of MODEL.md §5.2, (M, 24) = the first 24 entries of :func:`robot_state`.

    Same arguments as :func:`robot_state`; the ADM point mass has no torques and its velocity is not in
    its state.
    """
    pos = _arr("pos", pos, (2,))
    m = pos.shape[0]
    goal = _arr("goal", goal, (2,), m)
    boundary = _arr("boundary", boundary, (4,), m)
    op, ov, mask = _others(ped_pos, ped_vel, ped_mask, m)
    raw = np.concatenate([pos, goal - pos, boundary, _neighbour_block(pos, op, ov, mask, neighbours)], axis=1)
    return _normalise(raw, ADM_LAYOUT, _scene_scale(scene_size, m))


def social_from_state_columns() -> np.ndarray:
    """Indices into the 30-D state whose values equal ``normalise_social(σ)`` column for column.

    σ's 24 columns are state entries 3–24 and 29–30 (1-based, §5.1); used by tests and by code that wants
    R_θ's input from a stored state.
    """
    return np.r_[2:24, 28:30]
