"""Scene geometry: ray casts vs pymunk and closed forms, containment, swept collision, sampling, routing."""

import pickle

import numpy as np
import pymunk
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from idc.sim.scene import Scene, make_box_scene, make_scene

DIRS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])  # order of MODEL.md §5.1


def independent_space(vertices):
    """A pymunk space built here from the raw polygon, not from Scene (so the test is independent)."""
    space = pymunk.Space()
    for a, b in zip(vertices, vertices[1:] + vertices[:1], strict=True):
        space.add(pymunk.Segment(space.static_body, a, b, 0.0))
    return space


def in_l_shape(p):  # closed form of Ω₁ (MODEL.md §10.3)
    x, y = p[..., 0], p[..., 1]
    upper = (0 < x) & (x < 21.6) & (7.7 < y) & (y < 17.4)
    lower = (15.5 < x) & (x < 21.6) & (0 < y) & (y <= 7.7)
    return upper | lower


@pytest.mark.parametrize("name", ["eth", "corridor"])
def test_ray_distances_match_pymunk_segment_queries(name):
    scene = make_scene(name)
    space = independent_space([tuple(v) for v in scene.polygon.tolist()])
    rng = np.random.default_rng(1)
    p = scene.sample_free(rng, 200, margin=0.01)
    ours = scene.ray_distances(p)
    cap = scene.ray_max
    ref = np.empty_like(ours)
    for i, q in enumerate(p):
        for k, d in enumerate(DIRS):
            info = space.segment_query_first(tuple(q), tuple(q + cap * d), 0.0, pymunk.ShapeFilter())
            ref[i, k] = cap if info is None else info.alpha * cap
    np.testing.assert_allclose(ours, ref, atol=1e-9)


def test_ray_distances_closed_form_in_a_box_and_cap():
    scene = make_box_scene(-1.0, 2.0, 5.0, 6.0)
    rng = np.random.default_rng(2)
    p = np.c_[rng.uniform(-1, 5, 100), rng.uniform(2, 6, 100)]
    expect = np.c_[5 - p[:, 0], p[:, 0] + 1, 6 - p[:, 1], p[:, 1] - 2]
    np.testing.assert_allclose(scene.ray_distances(p), expect, atol=1e-12)
    big = make_box_scene(0, 0, 100, 100)
    np.testing.assert_allclose(big.ray_distances([[50.0, 10.0]]), [[30.0, 30.0, 30.0, 10.0]])
    np.testing.assert_allclose(big.ray_distances([[50.0, 10.0]], max_dist=5.0), [[5.0, 5.0, 5.0, 5.0]])


def test_ray_distances_see_the_block_of_scene_1():
    scene = make_scene("eth")
    # above the block, -Y hits the block top; in the lower arm, -X hits the block side
    np.testing.assert_allclose(scene.ray_distances([[5.0, 10.0], [18.0, 3.0]]),
                               [[16.6, 5.0, 7.4, 2.3], [3.6, 2.5, 14.4, 3.0]], atol=1e-12)


def test_contains_known_points_of_the_l_shape():
    scene = make_scene("eth")
    pts = np.array([[5, 5], [5, 8], [18, 3], [16, -0.1], [15.4, 7.6], [15.6, 7.6], [21.7, 10], [10, 17.5],
                    [0.2, 10], [15.6, 7.8]])
    np.testing.assert_array_equal(scene.contains(pts),
                                  [False, True, True, False, False, True, False, False, True, True])
    # margin: 0.2 m from the left wall; 0.14 m from the inner corner (15.5, 7.7)
    np.testing.assert_array_equal(scene.contains(pts[[8, 8, 9, 9]].reshape(2, 2, 2), margin=0.15),
                                  [[True, True], [False, False]])
    assert not scene.contains([[0.2, 10.0]], margin=0.3)[0]
    assert scene.contains(np.array([5.0, 8.0]))  # a single point works too


@settings(max_examples=200, deadline=None)
@given(st.floats(-1, 23), st.floats(-1, 19))
def test_contains_equals_closed_form_union_of_boxes(x, y):
    p = np.array([[x, y]])
    scene = make_scene("eth")
    on_edge = np.isclose([x, x, x, y, y, y], [0, 15.5, 21.6, 0, 7.7, 17.4], atol=1e-9).any()
    if not on_edge:
        assert scene.contains(p)[0] == in_l_shape(p)[0]


def test_wall_distance_and_closest_points_match_pymunk_nearest_queries():
    scene = make_scene("eth")
    space = independent_space([tuple(v) for v in scene.polygon.tolist()])
    rng = np.random.default_rng(3)
    p = np.c_[rng.uniform(-2, 24, 300), rng.uniform(-2, 20, 300)]
    ref = np.array([space.point_query_nearest(tuple(q), 100.0, pymunk.ShapeFilter()).distance for q in p])
    np.testing.assert_allclose(scene.wall_distance(p), ref, atol=1e-9)
    c = scene.closest_wall_points(p)
    assert c.shape == (300, 6, 2)
    np.testing.assert_allclose(np.linalg.norm(c - p[:, None], axis=-1).min(axis=1), ref, atol=1e-9)
    # closest points lie on their wall segments
    a, b = scene.walls[:, 0], scene.walls[:, 1]
    cross = (b - a)[:, 0] * (c - a)[..., 1] - (b - a)[:, 1] * (c - a)[..., 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-9)


def test_fast_disc_does_not_tunnel_through_a_thin_wall():
    # a 5 cm thick interior obstacle; a disc moving 1 m per step (≈10x the robot's top speed per 0.02 s
    # control step... and far more) jumps clean over it if only start and end are checked
    scene = make_box_scene(0, 0, 10, 10, obstacles=[[(5.0, 2.0), (5.05, 2.0), (5.05, 8.0), (5.0, 8.0)]])
    r = 0.36
    p0 = np.array([[4.4, 5.0], [4.4, 3.0], [3.0, 1.0]])
    p1 = np.array([[5.6, 5.0], [5.6, 3.0], [4.0, 1.0]])  # two crossings, one parallel move below it
    assert (scene.wall_distance(p0) > r).all() and (scene.wall_distance(p1) > r).all()
    hit, frac = scene.sweep_hits(p0, p1, r)
    np.testing.assert_array_equal(hit, [True, True, False])
    np.testing.assert_allclose(frac[:2], (5.0 - r - 4.4) / 1.2, atol=1e-6)
    assert frac[2] == 1.0


def test_sweep_moving_straight_at_a_wall_parallel_and_overlapping():
    scene = make_scene("corridor")
    r = 0.36
    hit, frac = scene.sweep_hits([[10.0, 4.0], [10.0, 8.0], [6.0, 4.0], [6.0, 0.2]],
                                 [[13.0, 4.0], [11.0, 8.0], [6.0, 4.0], [6.5, 0.2]], r)
    np.testing.assert_array_equal(hit, [True, False, False, True])
    np.testing.assert_allclose(frac, [(12.0 - r - 10.0) / 3.0, 1.0, 1.0, 0.0], atol=1e-6)


def test_sweep_sees_the_inner_corner_the_rays_miss():
    scene = make_scene("eth")
    r = 0.36
    p0, p1 = np.array([[15.0, 8.3]]), np.array([[16.1, 7.1]])  # cuts the corner (15.5, 7.7) by 4 cm
    assert scene.wall_distance(p0)[0] > r and scene.wall_distance(p1)[0] > r
    hit, frac = scene.sweep_hits(p0, p1, r)
    assert hit[0] and 0.0 < frac[0] < 1.0
    contact = p0 + frac[:, None] * (p1 - p0)
    assert scene.wall_distance(contact)[0] == pytest.approx(r, abs=1e-6)


def test_sweep_agrees_with_dense_sampling_on_random_moves():
    scene = make_scene("eth")
    r = 0.36
    rng = np.random.default_rng(4)
    p0 = scene.sample_free(rng, 400, margin=r)
    p1 = p0 + rng.uniform(-1.0, 1.0, size=p0.shape)
    hit, frac = scene.sweep_hits(p0, p1, r)
    s = np.linspace(0.0, 1.0, 2001)
    path = p0[:, None] + s[:, None] * (p1 - p0)[:, None]
    dist = scene.wall_distance(path.reshape(-1, 2)).reshape(400, -1)
    touching = dist < r
    ref_hit = touching.any(axis=1)
    clear = np.abs(dist.min(axis=1) - r) > 1e-3  # ignore grazing moves within sampling resolution
    assert hit.sum() > 20  # the sample contains plenty of hits
    np.testing.assert_array_equal(hit[clear], ref_hit[clear])
    first = np.where(ref_hit, touching.argmax(axis=1) / 2000.0, 1.0)
    np.testing.assert_allclose(frac[clear], first[clear], atol=1e-3)


def test_sample_free_respects_margin_avoid_and_separation_and_is_deterministic():
    scene = make_scene("eth")
    avoid = np.array([[18.5, 1.0], [2.0, 15.5]])
    kw = {"margin": 0.4, "avoid": avoid, "avoid_dist": 1.5, "min_sep": 0.6}
    pts = scene.sample_free(np.random.default_rng(5), 40, **kw)
    assert pts.shape == (40, 2)
    assert scene.contains(pts, margin=0.4).all()
    assert (np.linalg.norm(pts[:, None] - avoid, axis=-1) >= 1.5).all()
    d = np.linalg.norm(pts[:, None] - pts, axis=-1) + np.eye(40) * 9
    assert d.min() >= 0.6
    again = scene.sample_free(np.random.default_rng(5), 40, **kw)
    np.testing.assert_array_equal(pts, again)
    near = scene.sample_free(np.random.default_rng(6), 30, avoid=avoid, min_sep=2.0)  # avoid_dist = min_sep
    assert (np.linalg.norm(near[:, None] - avoid, axis=-1) >= 2.0).all()
    with pytest.raises(RuntimeError):
        make_box_scene(0, 0, 1, 1).sample_free(np.random.default_rng(0), 50, min_sep=0.6, max_rounds=20)


def test_route_goes_via_the_inner_corner_only_when_needed():
    scene = make_scene("eth")
    wp = [16.5, 8.7]
    p = np.array([[18.0, 2.0], [2.0, 15.0], [18.0, 2.0], [5.0, 10.0], [20.0, 8.0]])
    g = np.array([[2.0, 15.0], [18.0, 2.0], [20.0, 15.0], [10.0, 15.0], [20.0, 3.0]])
    np.testing.assert_array_equal(scene.route(p, g), [wp, wp, g[2], g[3], g[4]])
    # scraping the corner (passes 0.3 m from it) also counts as blocked
    assert scene.path_blocked([[10.0, 8.0]], [[20.0, 8.0]])[0]
    assert not scene.path_blocked([[10.0, 8.0]], [[20.0, 8.0]], clearance=0.2)[0]
    corridor = make_scene("corridor")
    np.testing.assert_array_equal(corridor.route(p[:1] * 0.5, g[:1] * 0.5), g[:1] * 0.5)


def test_presets_area_immutability_config_dict_and_pickle():
    eth, corridor = make_scene("eth"), make_scene("corridor")
    assert eth.area == pytest.approx(21.6 * 17.4 - 15.5 * 7.7)  # 256.51 m²
    assert corridor.area == pytest.approx(12 * 8.5) and corridor.bounds == (0.0, 0.0, 12.0, 8.5)
    np.testing.assert_array_equal(eth.reflex_vertices, [[15.5, 7.7]])
    assert eth.walls.shape == (6, 2, 2)
    with pytest.raises(ValueError):
        eth.walls[0, 0, 0] = 1.0
    cfg = {"name": "eth", "kind": "polygon",
           "polygon": [[0.0, 7.7], [15.5, 7.7], [15.5, 0.0], [21.6, 0.0], [21.6, 17.4], [0.0, 17.4]],
           "waypoints": [[16.5, 8.7]], "start": [18.5, 1.0], "goal": [2.0, 15.5], "n_pedestrians": 15,
           "t_max": 90.0}  # the keys of conf/scene/eth.yaml
    s = Scene.from_dict(cfg)
    np.testing.assert_array_equal(s.walls, eth.walls)
    np.testing.assert_array_equal(s.robot_start, [18.5, 1.0])
    box = Scene.from_dict({"name": "zara", "kind": "box", "polygon": [0, 0, 15, 12]})
    assert box.area == pytest.approx(180.0)
    with pytest.raises(ValueError):
        Scene("cw", [(0, 0), (0, 1), (1, 1), (1, 0)])
    with pytest.raises(ValueError):
        make_scene("nope")
    clone = pickle.loads(pickle.dumps(eth))
    eth.sweep_hits([[18.0, 3.0]], [[23.0, 3.0]], 0.3)  # builds the pymunk space before pickling another
    clone2 = pickle.loads(pickle.dumps(eth))
    for c in (clone, clone2):
        assert c.sweep_hits([[18.0, 3.0]], [[23.0, 3.0]], 0.3)[0][0]


@pytest.mark.parametrize("name", ["eth", "corridor"])
def test_compiled_sweep_matches_pymunk_segment_queries(name):
    """The compiled capsule cast against pymunk's swept-circle query (the reference), on random moves that
    start clear of the walls, many of them ending on or beyond one."""
    import pymunk

    scene = make_scene(name)
    r = 0.36
    rng = np.random.default_rng(12)
    p0 = scene.sample_free(rng, 600, margin=r + 1e-6)
    p1 = p0 + rng.uniform(-2.0, 2.0, size=p0.shape)
    hit, frac = scene.sweep_hits(p0, p1, r)
    space, flt = scene.space, pymunk.ShapeFilter()
    ref_hit, ref_frac = np.zeros(len(p0), bool), np.ones(len(p0))
    for i in range(len(p0)):
        info = space.segment_query_first(tuple(p0[i]), tuple(p1[i]), r, flt)
        if info is not None:
            ref_hit[i], ref_frac[i] = True, min(max(float(info.alpha), 0.0), 1.0)
    assert 50 < ref_hit.sum() < len(p0) - 50
    np.testing.assert_array_equal(hit, ref_hit)
    np.testing.assert_allclose(frac, ref_frac, atol=1e-9)
