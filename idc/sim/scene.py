"""Static scene geometry: walkable polygon, walls, ray casts, distances and swept collision.

This is the only module in idc that imports pymunk (ARCHITECTURE.md). The per-point queries (ray casts, wall
distance, point-in-polygon, path blocking, the swept disc, rejection sampling) are compiled numba kernels over
the walls as (S, 4) rows (``wall_rows``), which the simulator's own kernels call directly; pymunk's
:attr:`Scene.space` is kept as the reference the tests check the swept-disc contact against.

Geometry (MODEL.md §10.3), all lengths in metres, world frame X right, Y up:

* ``"eth"`` (scene 1): the L-shaped walkable region
  Ω₁ = [0, 21.6]×[7.7, 17.4] ∪ [15.5, 21.6]×[0, 7.7], polygon (0,7.7), (15.5,7.7), (15.5,0), (21.6,0),
  (21.6,17.4), (0,17.4); area 256.5 m²; inner-corner waypoint (16.5, 8.7); robot task (18.5,1) → (2,15.5).
* ``"corridor"`` (scene 2): Ω₂ = [0, 12]×[0, 8.5]; robot task (1,1) → (11,7.5).
* :func:`make_box_scene`: an axis-aligned box (ZARA replay and GOED, whose box is fitted to data).

A scene is a walkable polygon (CCW) with optional interior obstacle polygons (holes). Its walls are all
polygon edges. How the queries are done:

* ``contains``: crossing-number point-in-polygon over all edges (holes included by parity), and, for
  ``margin > 0``, ``wall_distance ≥ margin``. This is exact for any polygon, so the L-shape needs no special
  case; the union of two eroded boxes would wrongly drop a strip along their shared edge y = 7.7.
* ``ray_distances`` (MODEL.md §5.1): the four axis rays against every segment at once, closed form.
* ``closest_wall_points`` / ``wall_distance``: point-to-segment projection. Internally 2-D points are
  complex numbers (x + iy), one numpy call per vector operation, which the social-force kernel reuses.
* ``route`` (MODEL.md §10.2): the inner-corner waypoint rule of the L-shape, written as visibility: a
  straight path is *blocked* when it crosses a wall or passes within ``clearance`` (0.55 m) of a reflex
  corner; then the best waypoint is returned. In scene 1 this covers "start and goal in different arms"
  whenever the straight line would cut the block or scrape its corner; it does not detour walkers whose
  straight line between the arms clears the corner anyway (lower arm → upper-right part), and it does
  route a walker whose path inside the upper arm would graze the corner within the clearance.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pymunk
from numba import njit

ArrayLike = Any
DEFAULT_RAY_MAX = 30.0  # cap of the boundary distances d_{±X}, d_{±Y} [m] (MODEL.md §5.1)


def _points(p: ArrayLike) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    if p.shape[-1:] != (2,):
        raise ValueError(f"points must have a trailing axis of size 2, got shape {p.shape}")
    return p


def to_complex(p: ArrayLike) -> np.ndarray:
    """(..., 2) float points → (...) complex x + iy (a view when ``p`` is contiguous float64)."""
    p = np.ascontiguousarray(_points(p))
    return p.view(np.complex128)[..., 0]


def to_real(z: np.ndarray) -> np.ndarray:
    """(...) complex → (..., 2) float64."""
    z = np.ascontiguousarray(z, dtype=np.complex128)
    return z.view(np.float64).reshape(z.shape + (2,))


def _signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _edges(poly: np.ndarray) -> np.ndarray:
    return np.stack([poly, np.roll(poly, -1, axis=0)], axis=1)  # (V, 2, 2)


def _reflex(poly: np.ndarray, region_ccw: bool) -> np.ndarray:
    """Vertices of ``poly`` that are reflex as seen from the walkable region."""
    e_in = poly - np.roll(poly, 1, axis=0)
    e_out = np.roll(poly, -1, axis=0) - poly
    cross = e_in[:, 0] * e_out[:, 1] - e_in[:, 1] * e_out[:, 0]  # > 0: left turn
    if region_ccw:  # outer boundary, CCW: a right turn is a reflex corner of the region
        is_reflex = cross < -1e-12
    else:  # hole: its own convex corners are reflex corners of the region
        is_reflex = cross > 1e-12 if _signed_area(poly) > 0 else cross < -1e-12
    return poly[is_reflex]


class Scene:
    """Immutable walkable region with walls (MODEL.md §5.1, §7.4, §10.3).

    Args:
        name: scene name.
        polygon: (V, 2) vertices of the walkable region in CCW order [m].
        obstacles: interior obstacle polygons (holes), each (Vk, 2), any orientation.
        waypoints: (K, 2) routing waypoints (scene 1: the inner-corner point (16.5, 8.7)).
        robot_start, robot_goal: (2,) the scene's default robot task [m] (MODEL.md §10.3), or None.
        ray_max: cap of :meth:`ray_distances` [m].
        n_pedestrians, t_max: optional scene metadata (pedestrian count, episode time-out [s]), unused here.

    Attributes (read-only arrays): ``polygon``, ``obstacles``, ``walls`` (S, 2, 2), ``waypoints`` (K, 2),
    ``reflex_vertices`` (R, 2), ``bounds`` (xmin, ymin, xmax, ymax), ``area`` [m²], ``size`` (W, H).
    """

    def __init__(self, name: str, polygon: ArrayLike, obstacles: Sequence[ArrayLike] = (),
                 waypoints: ArrayLike = (), robot_start: ArrayLike | None = None,
                 robot_goal: ArrayLike | None = None, ray_max: float = DEFAULT_RAY_MAX,
                 n_pedestrians: int | None = None, t_max: float | None = None):
        poly = _points(polygon).reshape(-1, 2).copy()
        if len(poly) < 3:
            raise ValueError(f"scene '{name}': polygon needs at least 3 vertices, got {len(poly)}")
        if _signed_area(poly) <= 0:
            raise ValueError(f"scene '{name}': polygon vertices must be counter-clockwise")
        obs = [_points(o).reshape(-1, 2).copy() for o in obstacles]
        if any(len(o) < 3 for o in obs):
            raise ValueError(f"scene '{name}': every obstacle polygon needs at least 3 vertices")
        self.name = str(name)
        self.polygon = poly
        self.obstacles = tuple(obs)
        self.walls = np.concatenate([_edges(poly)] + [_edges(o) for o in obs], axis=0)
        self.waypoints = _points(np.asarray(waypoints, dtype=np.float64).reshape(-1, 2)).copy()
        self.reflex_vertices = np.concatenate([_reflex(poly, True)] + [_reflex(o, False) for o in obs])
        self.robot_start = None if robot_start is None else _points(robot_start).reshape(2).copy()
        self.robot_goal = None if robot_goal is None else _points(robot_goal).reshape(2).copy()
        self.ray_max = float(ray_max)
        self.n_pedestrians = n_pedestrians
        self.t_max = t_max
        lo, hi = poly.min(axis=0), poly.max(axis=0)
        self.bounds = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
        self.size = (float(hi[0] - lo[0]), float(hi[1] - lo[1]))
        self.area = _signed_area(poly) - sum(abs(_signed_area(o)) for o in obs)
        for arr in (self.polygon, self.walls, self.waypoints, self.reflex_vertices, *self.obstacles,
                    *(a for a in (self.robot_start, self.robot_goal) if a is not None)):
            arr.setflags(write=False)
        # complex segment form: start a, direction ab, 1/|ab|^2
        self._wa = to_complex(self.walls[:, 0])
        self._wab = to_complex(self.walls[:, 1]) - self._wa
        self._wab_conj = self._wab.conj()
        self._winv = 1.0 / np.abs(self._wab) ** 2
        self._reflex_c = to_complex(self.reflex_vertices)
        self._wends = np.stack([self._wa, self._wa + self._wab])[:, None, :]  # (2, 1, S)
        # (S, 4) rows (a_x, a_y, b_x, b_y) for the compiled kernels
        self.wall_rows = np.ascontiguousarray(self.walls.reshape(-1, 4))
        self.wall_rows.setflags(write=False)
        self.reflex_rows = np.ascontiguousarray(self.reflex_vertices.reshape(-1, 2))  # for the kernels
        self._space: pymunk.Space | None = None

    # ------------------------------------------------------------------ construction helpers
    @classmethod
    def from_dict(cls, cfg: Mapping[str, Any]) -> Scene:
        """Build from plain values, e.g. ``dataclasses.asdict(cfg.scene)``.

        Keys: name, polygon, obstacles, waypoints, start (or robot_start), goal (or robot_goal), ray_max,
        n_pedestrians, t_max, kind ("polygon" or "box"; a box gives ``polygon`` as [xmin, ymin, xmax, ymax]).
        Unknown keys raise ``TypeError``.
        """
        d = dict(cfg)
        kind = d.pop("kind", "polygon")
        for short, long in (("start", "robot_start"), ("goal", "robot_goal")):
            if short in d:
                d[long] = d.pop(short)
        if kind == "box":
            xmin, ymin, xmax, ymax = np.asarray(d.pop("polygon"), dtype=np.float64).reshape(4)
            d["polygon"] = [(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)]
        elif kind != "polygon":
            raise ValueError(f"scene kind must be 'polygon' or 'box', got {kind!r}")
        return cls(**d)

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_space"] = None  # pymunk space is rebuilt lazily after unpickling
        return state

    def __repr__(self) -> str:
        return f"Scene({self.name!r}, bounds={self.bounds}, walls={len(self.walls)}, area={self.area:.2f})"

    # ------------------------------------------------------------------ distances
    def wall_offsets(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Offsets from the closest point of every wall to complex points ``z`` (...,).

        Returns (dw (..., S) complex = z − closest point, t (..., S) the segment parameter in [0, 1]; 0 or 1
        means the closest point is a wall endpoint). The one point-to-segment projection of this module.
        """
        za = z[..., None] - self._wa
        t = (za * self._wab_conj).real * self._winv
        np.minimum(np.maximum(t, 0.0, out=t), 1.0, out=t)
        return za - t * self._wab, t

    def closest_complex(self, z: np.ndarray) -> np.ndarray:
        """Closest point (..., S) complex on every wall to complex points ``z`` (...,)."""
        return z[..., None] - self.wall_offsets(z)[0]

    def closest_wall_points(self, p: ArrayLike) -> np.ndarray:
        """(M, 2) points → (M, S, 2) closest point on each wall segment [m] (for SFM wall forces)."""
        return to_real(self.closest_complex(to_complex(p)))

    def wall_distance(self, p: ArrayLike) -> np.ndarray:
        """(..., 2) points → (...) Euclidean distance to the nearest wall [m] (inside or outside Ω)."""
        p = _points(p)
        rows = np.ascontiguousarray(p.reshape(-1, 2))
        out = np.empty(rows.shape[0])
        _wall_distance_rows(self.wall_rows, rows, out)
        return out.reshape(p.shape[:-1])

    def ray_distances(self, p: ArrayLike, max_dist: float | None = None) -> np.ndarray:
        """Boundary distances of MODEL.md §5.1: (..., 2) → (..., 4) = (d₊X, d₋X, d₊Y, d₋Y) [m].

        Distance along each axis direction to the first wall crossed, capped at ``max_dist`` (default
        ``ray_max``). Walls parallel to a ray are ignored by that ray. Compiled (:func:`ray_rows`).
        """
        p = _points(p)
        cap = self.ray_max if max_dist is None else float(max_dist)
        rows = np.ascontiguousarray(p.reshape(-1, 2))
        out = np.empty((rows.shape[0], 4))
        ray_rows(self.wall_rows, rows, cap, out)
        return out.reshape(p.shape[:-1] + (4,))

    def contains(self, p: ArrayLike, margin: float = 0.0) -> np.ndarray:
        """(..., 2) points → (...) bool: inside the walkable region and ≥ ``margin`` [m] from every wall."""
        p = _points(p)
        rows = np.ascontiguousarray(p.reshape(-1, 2))
        out = np.empty(rows.shape[0], dtype=np.bool_)
        _contains_rows(self.wall_rows, rows, float(margin), out)
        return out.reshape(p.shape[:-1])

    # ------------------------------------------------------------------ routing (MODEL.md §10.2)
    def path_blocked(self, p: ArrayLike, q: ArrayLike, clearance: float = 0.55) -> np.ndarray:
        """(M, 2), (M, 2) → (M,) bool: segment p→q crosses a wall or passes within ``clearance`` of a reflex
        corner (scene 1: the block corner (15.5, 7.7)). Compiled (:func:`path_blocked_1`)."""
        p, q = _points(p), _points(q)
        shape = np.broadcast_shapes(p.shape, q.shape)
        P = np.ascontiguousarray(np.broadcast_to(p, shape).reshape(-1, 2))
        Q = np.ascontiguousarray(np.broadcast_to(q, shape).reshape(-1, 2))
        out = np.empty(P.shape[0], dtype=np.bool_)
        _path_blocked_rows(self.wall_rows, self.reflex_rows, P, Q, float(clearance), out)
        return out.reshape(shape[:-1])

    def route(self, p: ArrayLike, goal: ArrayLike, clearance: float = 0.55) -> np.ndarray:
        """Next target (M, 2) for walkers at ``p`` heading for ``goal`` (MODEL.md §10.2, scene 1).

        ``goal`` itself when the straight path is not blocked (:meth:`path_blocked`) or the scene has no
        waypoints; otherwise the waypoint minimising |p − w| + |w − goal|. Stateless: callers that must not
        flip back and forth (pedestrians) keep their own "heading for the waypoint" flag.
        """
        p, goal = _points(p), _points(goal)
        if len(self.waypoints) == 0:
            return goal.copy()
        shape = np.broadcast_shapes(p.shape, goal.shape)
        P = np.ascontiguousarray(np.broadcast_to(p, shape).reshape(-1, 2))
        G = np.ascontiguousarray(np.broadcast_to(goal, shape).reshape(-1, 2))
        out = np.empty_like(P)
        route_rows(self.wall_rows, self.reflex_rows, self.waypoints, P, G, float(clearance), out)
        return out.reshape(shape)

    # ------------------------------------------------------------------ collision (MODEL.md §7.4)
    @property
    def space(self) -> pymunk.Space:
        """pymunk space holding one static zero-thickness Segment per wall (built once, lazily)."""
        if self._space is None:
            space = pymunk.Space()
            for (ax, ay), (bx, by) in self.walls:
                space.add(pymunk.Segment(space.static_body, (ax, ay), (bx, by), 0.0))
            self._space = space
        return self._space

    def sweep_hits(self, p0: ArrayLike, p1: ArrayLike, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """Continuous collision of discs of ``radius`` [m] moving straight from p0 to p1 (both (M, 2)).

        Returns ``hit`` (M,) bool and ``frac`` (M,) in [0, 1], the fraction of the move at first contact
        (1.0 when there is no hit, 0.0 when the start disc already overlaps a wall). Compiled
        (:func:`sweep_rows`: the moving centre cast against every wall's capsule); the tests check it
        against pymunk's ``segment_query_first`` on :attr:`space`.
        """
        p0 = np.ascontiguousarray(_points(p0).reshape(-1, 2))
        p1 = np.ascontiguousarray(_points(p1).reshape(-1, 2))
        frac = np.empty(p0.shape[0])
        hit = np.empty(p0.shape[0], dtype=np.bool_)
        sweep_rows(self.wall_rows, p0, p1, float(radius), hit, frac)
        return hit, frac

    # ------------------------------------------------------------------ sampling
    def sample_free(self, rng: np.random.Generator, n: int, margin: float = 0.0,
                    avoid: ArrayLike | None = None, avoid_dist: ArrayLike | None = None, min_sep: float = 0.0,
                    max_rounds: int = 1000) -> np.ndarray:
        """Rejection-sample ``n`` points (n, 2) uniformly in Ω with all constraints:

        * ≥ ``margin`` from every wall;
        * ≥ ``avoid_dist`` (scalar or (K,); None → ``min_sep``) from each of the ``avoid`` points (K, 2);
        * ≥ ``min_sep`` from each other.

        Candidates are drawn in rounds from the bounding box with ``rng`` only (same generator state → same
        points). Within a round a candidate is kept if no earlier valid candidate conflicts with it (a
        conservative, loop-free greedy). Raises ``RuntimeError`` if ``max_rounds`` rounds do not suffice.
        """
        av = np.empty((0, 2)) if avoid is None else np.ascontiguousarray(_points(avoid).reshape(-1, 2))
        dist = min_sep if avoid_dist is None else avoid_dist
        av_d = np.ascontiguousarray(np.broadcast_to(np.asarray(dist, dtype=np.float64), (len(av),)))
        xmin, ymin, xmax, ymax = self.bounds
        out, count = _sample_free(rng, self.wall_rows, xmin, ymin, xmax, ymax, int(n), float(margin), av, av_d,
                                  float(min_sep), int(max_rounds))
        if count >= n:
            return out
        raise RuntimeError(f"scene '{self.name}': could not place {n} points (margin={margin}, "
                           f"min_sep={min_sep}) in {max_rounds} rounds")


# ---------------------------------------------------------------------- factories
SCENE_PRESETS: dict[str, dict[str, Any]] = {
    "eth": {  # scene 1, MODEL.md §10.3
        "polygon": [(0.0, 7.7), (15.5, 7.7), (15.5, 0.0), (21.6, 0.0), (21.6, 17.4), (0.0, 17.4)],
        "waypoints": [(16.5, 8.7)], "robot_start": (18.5, 1.0), "robot_goal": (2.0, 15.5),
        "n_pedestrians": 15, "t_max": 90.0},
    "corridor": {  # scene 2
        "polygon": [(0.0, 0.0), (12.0, 0.0), (12.0, 8.5), (0.0, 8.5)],
        "robot_start": (1.0, 1.0), "robot_goal": (11.0, 7.5), "n_pedestrians": 10, "t_max": 45.0},
}


def make_scene(name: str, **overrides: Any) -> Scene:
    """Preset scene ``"eth"`` (scene 1) or ``"corridor"`` (scene 2); keyword overrides replace preset values
    (e.g. ``robot_start=(2, 9)``, ``ray_max=10``)."""
    if name not in SCENE_PRESETS:
        raise ValueError(f"unknown scene {name!r}; choose one of {sorted(SCENE_PRESETS)}")
    return Scene(name=name, **{**SCENE_PRESETS[name], **overrides})


def make_box_scene(xmin: float, ymin: float, xmax: float, ymax: float, name: str = "box",
                   **kwargs: Any) -> Scene:
    """Axis-aligned rectangular scene [xmin, xmax]×[ymin, ymax] (ZARA replay, GOED)."""
    if not (xmax > xmin and ymax > ymin):
        raise ValueError(f"empty box [{xmin}, {xmax}]x[{ymin}, {ymax}]")
    return Scene(name=name, polygon=[(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)], **kwargs)


# ---------------------------------------------------------------------- compiled kernels (walls as (S, 4) rows)
@njit(cache=True)
def wall_distance_1(W, x, y):
    """Distance from (x, y) to the nearest of the walls W (S, 4) [m] (point-to-segment projection)."""
    best = np.inf
    for k in range(W.shape[0]):
        ax, ay, abx, aby = W[k, 0], W[k, 1], W[k, 2] - W[k, 0], W[k, 3] - W[k, 1]
        zx, zy = x - ax, y - ay
        t = (zx * abx + zy * aby) / (abx * abx + aby * aby)
        t = min(max(t, 0.0), 1.0)
        d = math.hypot(zx - t * abx, zy - t * aby)
        best = min(best, d)
    return best


@njit(cache=True)
def _contains_rows(W, P, margin, out):
    """Crossing-number point-in-polygon over all walls (holes by parity), and wall distance ≥ margin if > 0."""
    for m in range(P.shape[0]):
        out[m] = inside_1(W, P[m, 0], P[m, 1], margin)


@njit(cache=True)
def _wall_distance_rows(W, P, out):
    for m in range(P.shape[0]):
        out[m] = wall_distance_1(W, P[m, 0], P[m, 1])


@njit(cache=True)
def _first_root(px, py, dx, dy, cx, cy, r):
    """Smallest alpha >= 0 with |p + alpha d - c| = r for a centre p outside the circle (inf if none)."""
    fx, fy = px - cx, py - cy
    a = dx * dx + dy * dy
    b = fx * dx + fy * dy
    c = fx * fx + fy * fy - r * r
    disc = b * b - a * c
    if b >= 0.0 or disc < 0.0 or a == 0.0:  # moving away, or the line misses the circle
        return np.inf
    return (-b - math.sqrt(disc)) / a


@njit(cache=True)
def sweep_1(W, x0, y0, x1, y1, r):
    """First contact of a disc of radius r moving straight from (x0, y0) to (x1, y1) with the walls W.

    Returns the fraction of the move at first contact in [0, 1] (0 when the start disc already overlaps a
    wall, i.e. its centre is closer than r) or -1 when there is none. The centre is cast against each wall's
    capsule (the segment dilated by r): its two sides and its two end circles."""
    if wall_distance_1(W, x0, y0) < r:
        return 0.0
    dx, dy = x1 - x0, y1 - y0
    if dx == 0.0 and dy == 0.0:
        return -1.0
    best = np.inf
    for k in range(W.shape[0]):
        ax, ay, bx, by = W[k, 0], W[k, 1], W[k, 2], W[k, 3]
        ex, ey = bx - ax, by - ay
        el = math.hypot(ex, ey)
        nx, ny = -ey / el, ex / el  # unit normal
        s0 = nx * (x0 - ax) + ny * (y0 - ay)  # signed distance of the start from the wall line
        sd = nx * dx + ny * dy
        if s0 * sd < 0.0:  # moving toward the line: the side face at distance r on the start's side
            side = r if s0 > 0.0 else -r
            alpha = (side - s0) / sd
            if alpha >= 0.0:
                u = ((x0 + alpha * dx - ax) * ex + (y0 + alpha * dy - ay) * ey) / (el * el)
                if 0.0 <= u <= 1.0 and alpha < best:
                    best = alpha
        alpha = _first_root(x0, y0, dx, dy, ax, ay, r)
        best = min(best, alpha)
        alpha = _first_root(x0, y0, dx, dy, bx, by, r)
        best = min(best, alpha)
    if best <= 1.0:
        return max(best, 0.0)
    return -1.0


@njit(cache=True)
def sweep_rows(W, P0, P1, r, hit, frac):
    for m in range(P0.shape[0]):
        f = sweep_1(W, P0[m, 0], P0[m, 1], P1[m, 0], P1[m, 1], r)
        hit[m] = f >= 0.0
        frac[m] = f if f >= 0.0 else 1.0


@njit(cache=True)
def rays_1(W, x, y, cap, out):
    """The four axis-ray distances (d+X, d-X, d+Y, d-Y) from (x, y) to the walls W, capped, into ``out``."""
    px, mx, py, my = np.inf, np.inf, np.inf, np.inf
    for k in range(W.shape[0]):
        ax, ay, bx, by = W[k, 0], W[k, 1], W[k, 2], W[k, 3]
        den = by - ay  # ray along x crosses walls that span y
        if den != 0.0:
            s = (y - ay) / den
            if 0.0 <= s <= 1.0:
                delta = ax + s * (bx - ax) - x
                if delta >= 0.0 and delta < px:
                    px = delta
                if delta <= 0.0 and -delta < mx:
                    mx = -delta
        den = bx - ax
        if den != 0.0:
            s = (x - ax) / den
            if 0.0 <= s <= 1.0:
                delta = ay + s * (by - ay) - y
                if delta >= 0.0 and delta < py:
                    py = delta
                if delta <= 0.0 and -delta < my:
                    my = -delta
    out[0], out[1], out[2], out[3] = min(px, cap), min(mx, cap), min(py, cap), min(my, cap)


@njit(cache=True)
def ray_rows(W, P, cap, out):
    for m in range(P.shape[0]):
        rays_1(W, P[m, 0], P[m, 1], cap, out[m])


@njit(cache=True)
def path_blocked_1(W, R, px, py, qx, qy, clearance):
    """Segment p→q properly crosses a wall, or passes within ``clearance`` of a reflex vertex (R (K, 2))."""
    dx, dy = qx - px, qy - py
    for k in range(W.shape[0]):
        ax, ay = W[k, 0], W[k, 1]
        abx, aby = W[k, 2] - ax, W[k, 3] - ay
        # p, q on opposite sides of the wall line, and the wall ends on opposite sides of pq
        sp = (px - ax) * aby - (py - ay) * abx
        sq = (qx - ax) * aby - (qy - ay) * abx
        sa = (ax - px) * dy - (ay - py) * dx
        sb = (W[k, 2] - px) * dy - (W[k, 3] - py) * dx
        if sp * sq < 0.0 and sa * sb < 0.0:
            return True
    if clearance > 0.0:
        den = max(dx * dx + dy * dy, 1e-18)
        for k in range(R.shape[0]):
            t = ((R[k, 0] - px) * dx + (R[k, 1] - py) * dy) / den
            t = min(max(t, 0.0), 1.0)
            if math.hypot(px + t * dx - R[k, 0], py + t * dy - R[k, 1]) < clearance:
                return True
    return False


@njit(cache=True)
def route_1(W, R, WP, px, py, gx, gy, clearance):
    """The target of :meth:`Scene.route` for one walker: the goal, or while :func:`path_blocked_1` the
    waypoint of WP (K, 2) minimising |p − w| + |w − g| (the first of equals)."""
    if WP.shape[0] == 0 or not path_blocked_1(W, R, px, py, gx, gy, clearance):
        return gx, gy
    best, k_best = np.inf, 0
    for k in range(WP.shape[0]):
        c = math.hypot(px - WP[k, 0], py - WP[k, 1]) + math.hypot(WP[k, 0] - gx, WP[k, 1] - gy)
        if c < best:
            best, k_best = c, k
    return WP[k_best, 0], WP[k_best, 1]


@njit(cache=True)
def route_rows(W, R, WP, P, G, clearance, out):
    for m in range(P.shape[0]):
        out[m, 0], out[m, 1] = route_1(W, R, WP, P[m, 0], P[m, 1], G[m, 0], G[m, 1], clearance)


@njit(cache=True)
def _path_blocked_rows(W, R, P, Q, clearance, out):
    for m in range(P.shape[0]):
        out[m] = path_blocked_1(W, R, P[m, 0], P[m, 1], Q[m, 0], Q[m, 1], clearance)


@njit(cache=True)
def _sample_free(rng, W, xmin, ymin, xmax, ymax, n, margin, av, av_d, min_sep, max_rounds):
    """:meth:`Scene.sample_free`: (points (n, 2), how many were placed). Each round draws 2·need + 8 candidates
    (x, y in turn, as ``rng.uniform(lo, hi, (m, 2))`` does), keeps those inside with the margin, clear of the
    avoid points and of the points kept so far, and drops a candidate closer than ``min_sep`` to any earlier
    candidate of the round that passed those tests (kept or not)."""
    out = np.empty((n, 2))
    count = 0
    for _ in range(max_rounds):
        need = n - count
        if need <= 0:
            return out, count
        m = 2 * need + 8
        c = np.empty((m, 2))
        for k in range(m):
            c[k, 0] = rng.uniform(xmin, xmax)
            c[k, 1] = rng.uniform(ymin, ymax)
        ok = np.zeros(m, dtype=np.bool_)
        for k in range(m):
            x, y = c[k, 0], c[k, 1]
            good = inside_1(W, x, y, margin)
            for a in range(av.shape[0]):
                if good and not math.hypot(x - av[a, 0], y - av[a, 1]) >= av_d[a]:
                    good = False
            if good and min_sep > 0.0:
                for a in range(count):
                    if not math.hypot(x - out[a, 0], y - out[a, 1]) >= min_sep:
                        good = False
                        break
            ok[k] = good
        first = count
        for k in range(m):
            if not ok[k]:
                continue
            keep = True
            if min_sep > 0.0:
                for i in range(k):
                    if ok[i] and math.hypot(c[i, 0] - c[k, 0], c[i, 1] - c[k, 1]) < min_sep:
                        keep = False
                        break
            if keep and count - first < need:
                out[count, 0], out[count, 1] = c[k, 0], c[k, 1]
                count += 1
    return out, count


@njit(cache=True)
def inside_1(W, x, y, margin):
    crossings = 0
    for k in range(W.shape[0]):
        ax, ay, bx, by = W[k, 0], W[k, 1], W[k, 2], W[k, 3]
        if (ay > y) != (by > y) and x < ax + (y - ay) * (bx - ax) / (by - ay):
            crossings += 1
    inside = crossings % 2 == 1
    if inside and margin > 0.0:
        inside = wall_distance_1(W, x, y) >= margin
    return inside
