"""Crowds: random walk (MODEL.md §10.1) and social force model (§10.2); determinism and batching."""

import numpy as np
import pytest

from idc.sim.crowd import Crowd, RandomWalkCrowd, SFMParams, SocialForceCrowd, make_crowd
from idc.sim.scene import make_box_scene, make_scene

R_P, R_R = 0.25, 0.36


def rngs_for(seeds):
    return [np.random.default_rng(s) for s in seeds]


def pair_min(pos):
    n = pos.shape[-2]
    d = np.linalg.norm(pos[..., :, None, :] - pos[..., None, :, :], axis=-1) + 1e9 * np.eye(n)
    return d.min()


def place(crowd, pos, vel, goal):
    """Put the pedestrians of env 0 of a social force crowd into a hand-made state."""
    crowd.pos[0], crowd.vel[0], crowd.goal[0] = pos, vel, goal
    crowd.via[0] = False


# ---------------------------------------------------------------------------------------------- random walk
def test_random_walk_spawn_rules_and_initial_speeds():
    scene = make_scene("eth")
    crowd = make_crowd("random_walk", scene, 15, 3)
    avoid = np.tile([[18.5, 1.0], [2.0, 15.5]], (3, 1, 1))
    crowd.reset(np.arange(3), rngs_for([0, 1, 2]), avoid=avoid)
    assert crowd.active.all() and np.isnan(crowd.goal).all()
    assert scene.contains(crowd.pos, margin=R_P).all()
    assert (np.linalg.norm(crowd.pos[:, :, None] - avoid[:, None], axis=-1) >= 1.5).all()
    assert pair_min(crowd.pos) >= 0.6
    speed = np.linalg.norm(crowd.vel, axis=-1)
    assert ((speed >= 0.5) & (speed <= 1.7)).all()
    assert (np.abs(crowd.vel) <= 1.2).all()


@pytest.mark.parametrize("name", ["eth", "corridor"])
def test_random_walk_stays_inside_and_respects_the_speed_cap(name):
    scene = make_scene(name)
    crowd = make_crowd("random_walk", scene, 15, 2)
    rngs = rngs_for([7, 8])
    crowd.reset(None, rngs)
    robot = np.array([[10.0, 10.0], [6.0, 4.0]])
    for _ in range(3000):  # 150 s
        crowd.step(None, rngs, robot_pos=robot)
        assert scene.contains(crowd.pos, margin=R_P - 1e-12).all()  # the whole body stays in Ω
        assert np.linalg.norm(crowd.vel, axis=-1).max() <= 1.8 + 1e-12
    assert crowd.respawns.sum() > 50  # walkers do reach the boundary and come back elsewhere


def test_random_walk_velocity_increment_is_bounded_between_respawns():
    scene = make_scene("corridor")
    crowd = make_crowd("random_walk", scene, 10, 1)
    rngs = rngs_for([3])
    crowd.reset(None, rngs)
    for _ in range(400):
        v, n0 = crowd.vel.copy(), crowd.respawns.copy()
        crowd.step(None, rngs)
        same = crowd.respawns == n0
        dv = crowd.vel - v
        uncapped = np.linalg.norm(crowd.vel, axis=-1) < 1.8 - 1e-9
        assert (np.abs(dv[same & uncapped]) <= 0.05 + 1e-12).all()
        np.testing.assert_allclose(crowd.pos[same], (crowd.positions_at(0.0))[same])


def test_respawns_keep_clear_of_the_robot():
    scene = make_box_scene(0, 0, 6, 6)
    crowd = make_crowd("random_walk", scene, 8, 1)
    rngs = rngs_for([11])
    crowd.reset(None, rngs)
    robot = np.array([[3.0, 3.0]])
    for _ in range(1000):
        n0 = crowd.respawns.copy()
        crowd.step(None, rngs, robot_pos=robot)
        new = crowd.respawns > n0
        assert (np.linalg.norm(crowd.pos[new] - robot[0], axis=-1) >= 1.5).all()
    assert crowd.respawns.sum() > 20


# ---------------------------------------------------------------------------------------------- social force
def test_sfm_head_on_walkers_avoid_contact():
    scene = make_box_scene(0, 0, 20, 4)
    for offset in (0.0, 0.1):  # exactly head-on (they stop), slightly offset (they pass)
        crowd = make_crowd("social_force", scene, 2, 1)
        rngs = rngs_for([0])
        crowd.reset(None, rngs)
        place(crowd, [[2, 2 + offset], [18, 2 - offset]], [[1.3, 0], [-1.3, 0]],
              [[19, 2 + offset], [1, 2 - offset]])
        closest = np.inf
        for _ in range(200):  # 10 s
            crowd.step(None, rngs)
            closest = min(closest, pair_min(crowd.pos[0]))
        assert closest > 2 * R_P
        assert crowd.respawns.sum() == 0
        if offset:
            assert crowd.pos[0, 0, 0] > 12 and crowd.pos[0, 1, 0] < 8  # they got past each other


def test_sfm_walker_pushing_at_a_wall_stops_short_of_it():
    scene = make_box_scene(0, 0, 10, 10)
    crowd = make_crowd("social_force", scene, 1, 1)
    rngs = rngs_for([0])
    crowd.reset(None, rngs)
    place(crowd, [[5, 5]], [[0, 1.69]], [[5, 12]])  # goal behind the wall, at the speed cap
    dist = []
    for _ in range(200):
        crowd.step(None, rngs)
        dist.append(scene.wall_distance(crowd.pos[0])[0])
    assert min(dist) > R_P  # not even the body touches it
    # equilibrium: driving force m v0/τ balances A exp((r − d)/B):  d = r + B ln(A τ/(m v0))
    p = SFMParams()
    assert dist[-1] == pytest.approx(p.radius + p.B * np.log(p.A * p.tau / (p.mass * p.v0)), abs=1e-3)


@pytest.mark.parametrize("name,n,min_goals", [("corridor", 10, 3), ("eth", 15, 1)])
def test_sfm_walkers_reach_goals_never_leave_and_respect_the_speed_cap(name, n, min_goals):
    scene = make_scene(name)
    crowd = make_crowd("social_force", scene, n, 2)
    rngs = rngs_for([1, 2])
    crowd.reset(None, rngs, avoid=np.tile([scene.robot_start, scene.robot_goal], (2, 1, 1)))
    for _ in range(1200):  # 60 s
        crowd.step(None, rngs)
        assert scene.contains(crowd.pos, margin=0.5 * R_P).all()
        assert (np.linalg.norm(crowd.vel, axis=-1) <= 1.3 * crowd.v0 + 1e-9).all()
    assert crowd.escapes.sum() == 0
    assert crowd.respawns.min() >= min_goals  # every walker reached goals (corridor: ≥ 3 in 60 s)


def test_sfm_routes_through_the_inner_corner_of_scene_1():
    scene = make_scene("eth")
    crowd = make_crowd("social_force", scene, 1, 1)
    rngs = rngs_for([0])
    crowd.reset(None, rngs)
    place(crowd, [[18.5, 2.0]], [[0, 0]], [[2.0, 15.0]])
    crowd._start_legs(0, slice(None))
    assert crowd.via[0, 0]
    track, via = [], []
    while crowd.respawns[0, 0] == 0 and len(track) < 1000:
        via.append(crowd.via[0, 0])
        crowd.step(None, rngs)
        track.append(crowd.pos[0, 0].copy())
    track, via = np.array(track), np.array(via)
    assert crowd.respawns[0, 0] == 1  # reached the goal in the other arm (within 50 s)
    switch = np.argmin(via)  # first step heading straight for the goal; never back to the waypoint
    assert switch > 0 and not via[switch:].any()
    assert np.linalg.norm(track[switch - 1] - [16.5, 8.7]) < 1.5 and track[switch - 1, 1] > 7.7
    assert scene.wall_distance(track).min() > 0.4  # kept clear of the block corner


def test_sfm_robot_is_invisible_by_default_and_repels_when_visible():
    scene = make_box_scene(0, 0, 20, 4)
    robot = np.array([[10.0, 2.0]])
    closest = {}
    for visible in (False, True):
        crowd = make_crowd("social_force", scene, 1, 1, robot_visible=visible)
        rngs = rngs_for([0])
        crowd.reset(None, rngs)
        place(crowd, [[2, 2.05]], [[1.3, 0]], [[19, 2.0]])
        closest[visible] = min(np.linalg.norm(crowd.pos[0, 0] - robot[0])
                               for _ in range(250) if crowd.step(None, rngs, robot_pos=robot) is None)
    assert closest[False] < 0.1  # walks straight through the robot
    assert closest[True] > R_P + R_R


def test_sfm_random_desired_speeds():
    crowd = make_crowd("social_force", make_scene("eth"), 15, 4, sfm_v0_random=True)
    crowd.reset(None, rngs_for(range(4)))
    assert ((crowd.v0 >= 0.8) & (crowd.v0 <= 1.8)).all() and np.unique(crowd.v0).size > 30


# ---------------------------------------------------------------------------------------------- determinism
def run(kind, scene, seeds, steps, env_schedule=None, **kw):
    crowd = make_crowd(kind, scene, 12, len(seeds), **kw)
    rngs = rngs_for(seeds)
    crowd.reset(np.arange(len(seeds)), rngs)
    traj = []
    for k in range(steps):
        ids = np.arange(len(seeds)) if env_schedule is None else env_schedule(k)
        crowd.step(ids, rngs)
        traj.append(np.concatenate([crowd.pos, crowd.vel], axis=-1).copy())
    return np.array(traj), crowd


@pytest.mark.parametrize("kind", ["random_walk", "social_force"])
def test_same_seeds_give_identical_arrays(kind):
    scene = make_scene("eth")
    a, ca = run(kind, scene, [5, 6], 300)
    b, cb = run(kind, scene, [5, 6], 300)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ca.respawns, cb.respawns)
    assert ca.respawns.sum() > 0  # respawn draws are exercised
    c, _ = run(kind, scene, [5, 7], 300)
    assert not np.array_equal(a[:, 1], c[:, 1])


@pytest.mark.parametrize("kind", ["random_walk", "social_force"])
def test_env_trajectory_is_independent_of_the_batch(kind):
    scene = make_scene("corridor")
    alone, _ = run(kind, scene, [21], 300)
    batched, _ = run(kind, scene, [20, 21, 22, 23], 300)
    np.testing.assert_array_equal(batched[:, 1], alone[:, 0])
    # env 1 stepped with changing company and at changing places in env_ids: [0, 1] on even steps,
    # [1, 3, 2] on odd steps; it follows the same trajectory (the others just wait when left out)
    mixed, _ = run(kind, scene, [20, 21, 22, 23], 300,
                   env_schedule=lambda k: np.array([0, 1]) if k % 2 == 0 else np.array([1, 3, 2]))
    np.testing.assert_array_equal(mixed[:, 1], alone[:, 0])


def test_contact_forces_in_one_env_do_not_change_another():
    # the body/friction terms are only evaluated when some pair in the batch overlaps; that must not alter
    # the envs without contact
    scene = make_scene("corridor")

    def trajectories(seeds, squeeze):
        crowd = make_crowd("social_force", scene, 6, len(seeds))
        rngs = rngs_for(seeds)
        crowd.reset(None, rngs)
        for e in squeeze:  # two walkers of env e overlapping by 10 cm, pushed together
            crowd.pos[e, :2] = [[6.0, 4.0], [6.4, 4.0]]
            crowd.vel[e, :2] = [[1.0, 0.0], [-1.0, 0.0]]
        out = []
        for _ in range(100):
            crowd.step(None, rngs)
            out.append(crowd.pos.copy())
        return np.array(out)

    both = trajectories([0, 1], squeeze=[1])
    np.testing.assert_array_equal(both[:, 0], trajectories([0], squeeze=[])[:, 0])
    np.testing.assert_array_equal(both[:, 1], trajectories([1], squeeze=[0])[:, 0])
    assert np.linalg.norm(both[0, 1, 0] - both[0, 1, 1]) > 0.4  # the contact force did push them apart


def test_partial_reset_leaves_other_envs_untouched():
    scene = make_scene("corridor")
    crowd = make_crowd("social_force", scene, 10, 3)
    rngs = rngs_for([0, 1, 2])
    crowd.reset(None, rngs)
    for _ in range(20):
        crowd.step(None, rngs)
    keep = crowd.pos[[0, 2]].copy()
    crowd.reset(np.array([1]), rngs)
    np.testing.assert_array_equal(crowd.pos[[0, 2]], keep)
    np.testing.assert_array_equal(crowd.respawns[1], 0)


# ---------------------------------------------------------------------------------------------- factory
def test_make_crowd_kinds_aliases_and_errors():
    scene = make_scene("corridor")
    assert isinstance(make_crowd("random_walk", scene, 3, 2), RandomWalkCrowd)
    sfm = make_crowd("social_force", scene, 3, 2, sfm_v0=1.1, sfm_lambda=0.3, dv=0.05, kind="social_force")
    assert isinstance(sfm, SocialForceCrowd) and isinstance(sfm, Crowd)
    assert sfm.params.v0 == 1.1 and sfm.params.anisotropy == 0.3
    assert sfm.pos.shape == (2, 3, 2) and sfm.radius == 0.25 and sfm.dt == 0.05
    with pytest.raises(ValueError):
        make_crowd("zara_replay", scene, 3, 2)
    with pytest.raises(TypeError):
        make_crowd("random_walk", scene, 3, 2, tau=0.5)
    crowd = make_crowd("random_walk", scene, 3, 2)
    crowd.reset(None, rngs_for([0, 1]))
    np.testing.assert_allclose(crowd.positions_at(0.02), crowd.pos + 0.02 * crowd.vel)
