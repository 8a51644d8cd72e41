"""ZARA replay crowd, the GOED-replay environment E_G (MODEL.md §8.6–§8.7), on the real zara01/zara02 files.

Ground truth comes from the track table itself (a dense (pedestrian, sample) table built here, independently
of idc.envs.replay) and from the GOED builder's parquet for the same pedestrians.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from idc import params
from idc.config import load_config
from idc.data.goed import FEATURE_COLUMNS, fit_walkable_box
from idc.envs import replay
from idc.errors import ConfigError, IdcError
from idc.params import make_sim
from idc.sim import crowd as crowd_models
from idc.sim.scene import make_box_scene
from idc.stages import fetch
from idc.stages import goed as goed_stage

SCENES = ("zara01", "zara02")
SAMPLE_DT, PED_DT, RATIO = 0.4, 0.05, 8


@pytest.fixture(scope="module")
def root(tmp_path_factory, data_source):
    """A temp project with the data fetched and the GOED built (shared by the tests of this module)."""
    path = tmp_path_factory.mktemp("replay")
    cfg = load_config([f"paths.root={path}", "tracking.enabled=false", f"data.source={data_source}"])
    fetch.run(cfg)
    goed_stage.run(cfg)
    return path


def _cfg(root, *overrides):
    return load_config([f"paths.root={root}", "tracking.enabled=false", *overrides])


@pytest.fixture(scope="module")
def goed(root):
    return pd.read_parquet(root / "data" / "goed" / "goed.parquet")


@pytest.fixture(scope="module", params=SCENES)
def scene_replay(request, root):
    """(scene name, cfg, Scene, ReplayCrowd with one env per episode, tracks, truth table)."""
    name = request.param
    cfg = _cfg(root, f"scene={name}", "crowd=zara_replay")
    box_scene, probe = params.make_replay(cfg, 1)
    E = probe.data.n_episodes
    _, crowd = params.make_replay(cfg, E)
    tracks = goed_stage.load_tracks(cfg, name)
    return name, cfg, box_scene, crowd, tracks, _truth(tracks)


def _truth(tracks):
    """Dense table of the recording: positions (peds, samples, 2), presence (peds, samples), id → row."""
    ids = np.unique(tracks["ped"].to_numpy())
    step = int(tracks.attrs["frame_step"])
    fmin = int(tracks["frame"].min())
    g = (tracks["frame"].to_numpy() - fmin) // step
    pi = np.searchsorted(ids, tracks["ped"].to_numpy())
    n_g = int(g.max()) + 64  # + 25 s of absence: episode windows run past the recording's end
    pos = np.zeros((ids.size, n_g, 2))
    present = np.zeros((ids.size, n_g), dtype=bool)
    pos[pi, g] = tracks[["x", "y"]].to_numpy()
    present[pi, g] = True
    return {"ids": ids, "pos": pos, "present": present, "fmin": fmin, "step": step}


def _sweep(crowd, k_cap: int = 1000):
    """Reset env e to episode e and yield (k, pos, vel, active, recorded ids) for every pedestrian step k
    until the longest episode's stored horizon or ``k_cap`` (50 s; zara02's longest track is 233 s)."""
    E = crowd.data.n_episodes
    ids = np.arange(E)
    rngs = [np.random.default_rng(i) for i in range(E)]
    crowd.queue(ids, ids)
    crowd.reset(ids, rngs)
    k_end = min(int((crowd.data.rows.max() - 2) * RATIO), k_cap)
    for k in range(k_end + 1):
        if k:
            crowd.step(ids, rngs)
        yield k, crowd.pos.copy(), crowd.vel.copy(), crowd.active.copy(), crowd.recorded_ids()


# ------------------------------------------------------------------------------------------ scene and tasks
@pytest.mark.parametrize("name", SCENES)
def test_scene_is_the_fitted_box_and_matches_the_yaml(root, name):
    cfg = _cfg(root, f"scene={name}", "crowd=zara_replay")
    scene, crowd = params.make_replay(cfg, 2)
    box = fit_walkable_box(goed_stage.load_tracks(cfg, name), cfg.goed.box_pad)
    assert scene.bounds == pytest.approx(box, abs=1e-12)
    np.testing.assert_allclose(np.array(cfg.scene.polygon)[[0, 2]].ravel(), box, atol=1e-6)
    assert crowd.kind == "zara_replay" and crowd_models.CROWD_KINDS["zara_replay"] is replay.ReplayCrowd
    assert crowd.radius == cfg.env.r_ped and crowd.dt == cfg.env.ped_dt


def test_tasks_equal_the_goed_rows(scene_replay, goed):
    name, cfg, _, crowd, _, _ = scene_replay
    d = crowd.data
    g = goed[goed["scene"] == name]
    assert sorted(d.target) == sorted(g["ped"].unique())  # same eligibility as the GOED
    crowd.queue(np.arange(d.n_episodes), np.arange(d.n_episodes))
    crowd.reset(None, [np.random.default_rng(0)] * d.n_episodes)
    task = crowd.episode_tasks(np.arange(d.n_episodes))
    first = g[g["step"] == 0].set_index("ped").loc[d.target]
    n_steps = g.groupby("ped")["step"].max().loc[d.target].to_numpy() + 1  # GOED drops the last frame
    np.testing.assert_array_equal(task["start"], first[["x", "y"]].to_numpy())
    np.testing.assert_array_equal(task["goal"], first[["goal_x", "goal_y"]].to_numpy())
    # own velocity σ[22:24] of the GOED's first row: the forward difference (p1 − p0)/0.4
    np.testing.assert_allclose(task["start_vel"], first[list(FEATURE_COLUMNS[22:24])].to_numpy(), atol=1e-12)
    np.testing.assert_allclose(task["t_max"], n_steps * SAMPLE_DT + cfg.crowd.replay_time_slack, atol=1e-9)
    np.testing.assert_array_equal(d.goed_episode, first["episode"].to_numpy())
    np.testing.assert_allclose(d.t0, first["t"].to_numpy(), atol=1e-9)


@pytest.mark.parametrize("split", ["train", "val"])
def test_split_matches_the_goed_parquet(root, goed, split):
    for name in SCENES:
        _, crowd = params.make_replay(_cfg(root, f"scene={name}", "crowd=zara_replay",
                                           f"crowd.replay_split={split}"), 1)
        want = goed[(goed["scene"] == name) & (goed["split"] == split)]["ped"].unique()
        assert want.size > 0
        assert sorted(crowd.data.target) == sorted(want)


# ------------------------------------------------------------------------------------------ replay
def test_replay_exact_at_samples_linear_between_and_consistent(scene_replay):
    """Positions equal the recorded samples at sample times, are the linear interpolation in between, the
    reported velocity is the difference quotient of consecutive positions, the target is never in the crowd,
    and the active set is exactly who is recorded at that time."""
    _, _, _, crowd, _, tr = scene_replay
    d = crowd.data
    tgt_row = np.searchsorted(tr["ids"], d.target)
    g0 = (d.frame0 - tr["fmin"]) // tr["step"]
    horizon = (d.rows - 2) * RATIO
    present = tr["present"]
    n_g = present.shape[1]
    prev = None
    checked = {"sample": 0, "between": 0, "vel": 0}
    for k, pos, vel, act, rid in _sweep(crowd):
        live = k <= horizon  # episodes whose stored horizon is not yet exceeded
        j, m = divmod(k, RATIO)
        g = np.minimum(g0 + j, n_g - 2)
        # the active set: everybody recorded at this time except the target (ids unique per env)
        pres_now = present[:, g].T  # (E, peds)
        if m:
            pres_now = pres_now & present[:, g + 1].T
        pres_now[np.arange(d.n_episodes), tgt_row] = False
        assert np.all(act.sum(1)[live] == pres_now.sum(1)[live])
        e_idx, s_idx = np.nonzero(act & live[:, None])
        p_row = np.searchsorted(tr["ids"], rid[e_idx, s_idx])
        assert np.all(tr["ids"][p_row] == rid[e_idx, s_idx])
        assert np.all(pres_now[e_idx, p_row])
        assert not np.any(rid[e_idx, s_idx] == d.target[e_idx])
        assert np.all((rid >= 0) == act)
        # positions
        p0 = tr["pos"][p_row, g[e_idx]]
        if m == 0:
            np.testing.assert_array_equal(pos[e_idx, s_idx], p0)  # exact at sample times
            checked["sample"] += e_idx.size
        else:
            p1 = tr["pos"][p_row, g[e_idx] + 1]
            np.testing.assert_allclose(pos[e_idx, s_idx], p0 + (m / RATIO) * (p1 - p0), rtol=0, atol=1e-12)
            checked["between"] += e_idx.size
        # velocities: (pos[k+1] − pos[k]) / dt = vel[k] wherever the same pedestrian is active at both
        if prev is not None:
            ppos, pvel, pact, prid = prev
            same = pact & act & (prid == rid) & live[:, None]
            np.testing.assert_allclose((pos - ppos)[same] / PED_DT, pvel[same], rtol=0, atol=1e-9)
            checked["vel"] += int(same.sum())
        assert np.isfinite(pos).all() and np.isfinite(vel).all()
        prev = (pos, vel, act, rid)
    assert min(checked.values()) > 1000


def test_slots_padding_and_n(scene_replay):
    """n is the largest number of others recorded at one sample time in any episode window; slots an episode
    does not need are never active and are parked outside the box."""
    _, _, scene, crowd, _, tr = scene_replay
    d = crowd.data
    g0 = (d.frame0 - tr["fmin"]) // tr["step"]
    most = 0
    for e in range(d.n_episodes):
        rows = d.episode_rows(e)
        g = np.arange(g0[e], min(g0[e] + d.rows[e], tr["present"].shape[1]))
        others = tr["present"][:, g].copy()
        others[np.searchsorted(tr["ids"], d.target[e])] = False
        need = int(others.sum(0).max())
        most = max(most, need)
        act = d.active[rows]
        assert act.sum(1).max() == need
        assert not act[:, need:].any()  # greedy colouring fills the lowest slots first: the rest is padding
        unused = ~act.any(0)
        assert np.all(d.pos[rows][:, unused] < np.array(scene.bounds[:2]) - 100.0)
    assert crowd.n == d.n == most


def test_determinism_and_order(root):
    cfg = _cfg(root, "scene=zara01", "crowd=zara_replay", "robot=point_mass")

    def run(seed, steps=30):
        sim = make_sim(cfg, batch_size=6, seed=seed)
        sim.reset()
        eps = [sim.crowd.episode.copy()]
        ped = []
        for _ in range(steps):
            sim.step(np.zeros((6, 2)))
            ped.append(sim.pedestrians())
        sim.reset()
        eps.append(sim.crowd.episode.copy())
        return np.concatenate(eps), ped, sim.start.copy()

    a, b, c = run(3), run(3), run(4)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[2], b[2])
    for (p1, v1, m1), (p2, v2, m2) in zip(a[1], b[1]):
        np.testing.assert_array_equal(p1, p2)
        np.testing.assert_array_equal(v1, v2)
        np.testing.assert_array_equal(m1, m2)
    assert not np.array_equal(a[0], c[0])
    # re-seeding an env at reset fixes its episode whatever happened before
    sim = make_sim(cfg, batch_size=3)
    sim.reset(seeds=[11, 12, 13])
    first = sim.crowd.episode.copy()
    sim.reset()
    sim.reset(seeds=[11, 12, 13])
    np.testing.assert_array_equal(sim.crowd.episode, first)
    # cycle: B envs sweep one seeded permutation, every episode once per ceil(E / B) resets per env
    sim = make_sim(_cfg(root, "scene=zara01", "crowd=zara_replay", "robot=point_mass",
                        "crowd.replay_order=cycle"), batch_size=8)
    E = sim.crowd.data.n_episodes
    seen = []
    for _ in range(-(-E // 8)):
        sim.reset()
        seen.extend(sim.crowd.episode.tolist())
    assert sorted(set(seen)) == list(range(E))


# ------------------------------------------------------------------------------------------ NavSim
def _expert_replay(root, name, *overrides):
    """Drive the point-mass learner with the target's own recorded velocities (GOED expert actions) in every
    episode of ``name``; returns (outcomes (E,), max position error on unclipped episodes, #unclipped)."""
    cfg = _cfg(root, f"scene={name}", "crowd=zara_replay", "robot=point_mass", *overrides)
    sim = make_sim(cfg, batch_size=32)
    d = sim.crowd.data
    tr = goed_stage.load_tracks(cfg, name).sort_values(["ped", "frame"])
    xy = {p: g[["x", "y"]].to_numpy() for p, g in tr.groupby("ped")}
    outcomes, err, unclipped = [], 0.0, 0
    for first in range(0, d.n_episodes, sim.B):
        n = min(sim.B, d.n_episodes - first)
        ids = np.arange(n)
        sim.crowd.queue(ids, first + ids)
        sim.reset(ids)
        sim.done[n:] = True
        tracks = [xy[d.target[first + i]] for i in ids]
        vel = [np.diff(t, axis=0) / SAMPLE_DT for t in tracks]
        ok = np.array([np.abs(v).max() <= sim.pm.v_max for v in vel])
        m = 0
        while not sim.done.all():
            act = np.zeros((sim.B, 2))
            for i in ids:
                act[i] = vel[i][min(m, len(vel[i]) - 1)] / sim.pm.v_max
            sim.step(act)
            m += 1
            for i in ids[ok & (sim.outcome[:n] == 0)]:  # still running: exactly on the recorded track
                err = max(err, float(np.abs(sim.q[i, :2] - tracks[i][m]).max()))
        outcomes.append(sim.outcome[:n].copy())
        unclipped += int(ok.sum())
        assert np.all(sim.t[:n] <= sim.t_max[:n] + 1e-9)
    return np.concatenate(outcomes), err, unclipped


def test_point_mass_replaying_the_expert_zara01(root):
    """The learner replaying the target's own actions follows the recorded track exactly (where the speeds are
    within the point mass's per-axis limit) and ends every episode at the goal or at a collision, never a
    time-out. Real pedestrians walk in pairs well inside r_R + r_P = 0.61 m of each other, so with the
    robot-sized point mass many recorded tracks count as collisions: the bound is the measured goal rate,
    64/148 = 0.43."""
    out, err, unclipped = _expert_replay(root, "zara01")
    assert unclipped > 50 and err < 1e-9
    assert set(np.unique(out)) <= {1, 2}
    assert (out == 1).mean() >= 0.40


@pytest.mark.slow
@pytest.mark.parametrize("name, overrides, bound", [
    ("zara01", ["robot.radius=0.25"], 0.65),  # pedestrian-sized learner: measured 101/148 = 0.68
    ("zara02", [], 0.19),  # measured 42/201 = 0.21: zara02 has more groups walking < 0.5 m apart
    ("zara02", ["robot.radius=0.25"], 0.39),  # measured 83/201 = 0.41
])
def test_point_mass_replaying_the_expert(root, name, overrides, bound):
    out, err, unclipped = _expert_replay(root, name, *overrides)
    assert unclipped > 50 and err < 1e-9
    assert set(np.unique(out)) <= {1, 2}
    assert (out == 1).mean() >= bound


def _sigma_along_expert_replay(root, goed):
    """σ (MODEL.md §5.3) the env computes at each 0.4 s decision while a point learner (radius 0, fast
    enough never to clip) replays the expert actions of every zara01 episode, next to the GOED rows' σ.
    Returns (env σ, GOED σ, step) for every GOED row reached before the episode ends."""
    from idc.envs import observation

    cfg = _cfg(root, "scene=zara01", "crowd=zara_replay", "robot=point_mass", "robot.v_max=5.0",
               "robot.radius=0.0", "env.r_ped=0.0")
    g = goed[goed["scene"] == "zara01"].sort_values(["ped", "step"])
    sim = make_sim(cfg, batch_size=len(g["ped"].unique()))
    d = sim.crowd.data
    sim.crowd.queue(np.arange(sim.B), np.arange(sim.B))
    sim.reset()
    per = {p: (r[list(FEATURE_COLUMNS)].to_numpy(), r[["action_vx", "action_vy"]].to_numpy())
           for p, r in g.groupby("ped")}
    rows = [per[p] for p in d.target]
    mine, theirs, steps = [], [], []
    for m in range(max(len(f) for f, _ in rows)):
        pos, vel = sim.q[:, :2], sim.qd[:, :2]
        pp, pv, pm = sim.pedestrians()
        sig = observation.social_features(pos, vel, sim.goal, sim.scene.ray_distances(pos), pp, pv, pm)
        live = [i for i, (f, _) in enumerate(rows) if m < len(f) and sim.outcome[i] == 0]
        if not live:
            break
        mine.append(sig[live])
        theirs.append(np.stack([rows[i][0][m] for i in live]))
        steps.append(np.full(len(live), m))
        act = np.zeros((sim.B, 2))
        for i in live:
            act[i] = rows[i][1][m] / sim.pm.v_max
        sim.step(act)
    return np.concatenate(mine), np.concatenate(theirs), np.concatenate(steps)


def test_learner_sigma_matches_goed_goal_boundary_and_own_velocity(root, goed):
    """Replaying the expert, the learner's own part of σ (relative goal, the 4 box distances, own velocity)
    equals the GOED row at every step: same start, start velocity, goal, box and expert track."""
    mine, theirs, _ = _sigma_along_expert_replay(root, goed)
    own = [0, 1, 2, 3, 4, 5, 22, 23]
    # every row until the learner is within goal_eps = 0.3 m of the goal (a slow last step or two ends early)
    assert len(mine) >= 0.97 * len(goed[goed["scene"] == "zara01"])
    np.testing.assert_allclose(mine[:, own], theirs[:, own], rtol=0, atol=1e-9)


def test_neighbour_sigma_matches_goed_after_the_first_step(root, goed):
    mine, theirs, step = _sigma_along_expert_replay(root, goed)
    np.testing.assert_allclose(mine[step >= 1], theirs[step >= 1], rtol=0, atol=1e-9)


def test_fmwr_runs_replay_episodes_to_completion(root):
    from idc.controllers.goal_pd import goal_pd_torque

    cfg = _cfg(root, "scene=zara01", "crowd=zara_replay")
    sim = make_sim(cfg, batch_size=3)
    assert sim.s.mode == "idc"
    short = np.argsort(sim.crowd.data.duration)[:3]  # the three shortest episodes keep this fast
    sim.crowd.queue(np.arange(3), short)
    sim.reset()
    np.testing.assert_array_equal(sim.start, sim.crowd.data.start[short])
    np.testing.assert_array_equal(sim.qd[:, :2], sim.crowd.data.start_vel[short])
    steps = 0
    while not sim.done.all():
        out = sim.step(goal_pd_torque(sim))
        assert np.isfinite(out["reward"]).all() and np.isfinite(out["obs"]).all()
        steps += 1
    assert np.all(sim.outcome > 0)
    assert np.all(sim.t <= sim.crowd.data.t_max[short] + 1e-9)
    assert steps > 10


# ------------------------------------------------------------------------------------------ errors, CLI
def test_errors(root, tmp_path, data_source):
    with pytest.raises(ConfigError, match="needs a recorded scene"):
        make_sim(_cfg(root, "crowd=zara_replay"), batch_size=1)  # scene=eth has no data_scene
    with pytest.raises(ConfigError, match="replay_split"):
        params.make_replay(_cfg(root, "scene=zara01", "crowd=zara_replay", "crowd.replay_split=test"), 1)
    with pytest.raises(ConfigError, match="replay_order"):
        params.make_replay(_cfg(root, "scene=zara01", "crowd=zara_replay", "crowd.replay_order=random"), 1)
    with pytest.raises(IdcError, match="idc data fetch"):  # nothing fetched into this root
        params.make_replay(_cfg(tmp_path, "scene=zara02", "crowd=zara_replay"), 1)
    scene, crowd = params.make_replay(_cfg(root, "scene=zara01", "crowd=zara_replay"), 1)
    with pytest.raises(ValueError, match="make_replay"):
        crowd_models.make_crowd("zara_replay", scene, crowd.n, 1)
    with pytest.raises(ValueError, match="queue"):
        crowd.queue([0], [crowd.data.n_episodes])


def test_cli_error_is_one_line(idc):
    """In this process (`idc sim` in a fresh interpreter is tests/test_cli.py::test_sim_point_mass)."""
    res = idc("sim", "crowd=zara_replay")
    assert res.returncode == 2
    assert res.stderr.strip().startswith("error: crowd=zara_replay needs a recorded scene")
    assert "Traceback" not in res.stderr


@pytest.mark.slow
def test_cli_sim_zara01_replay(idc, data_source):
    assert idc("data", "fetch", f"data.source={data_source}").returncode == 0
    res = idc("sim", "scene=zara01", "crowd=zara_replay", "sim.episodes=2")
    assert res.returncode == 0, res.stderr
    dest = idc.root / "outputs" / "sim" / "zara01-fmwr-zara_replay-goal_pd"
    summary = json.loads((dest / "summary.json").read_text())
    assert len(summary["episodes"]) == 2
    cfg = _cfg(idc.root, "scene=zara01", "crowd=zara_replay")
    _, crowd = params.make_replay(cfg, 1)
    starts = {tuple(np.round(s, 9)) for s in crowd.data.start}
    for ep in summary["episodes"]:
        assert tuple(np.round(ep["start"], 9)) in starts  # the sim's start is a recorded target's start
        assert ep["outcome"] in {"goal", "collision", "timeout"}
    assert (dest / "fig_trajectory_0.png").stat().st_size > 10_000
    peds = pd.read_csv(dest / "pedestrians.csv")
    box = fit_walkable_box(goed_stage.load_tracks(cfg, "zara01"), cfg.goed.box_pad)
    assert len(peds) > 0
    assert peds["x"].between(box[0], box[2]).all() and peds["y"].between(box[1], box[3]).all()


# ------------------------------------------------------------------------------------------ hand-built recording
def _toy_tracks():
    """Target 0 walks frames 0-10 along y = 0; A (frames 0-3) and C (2-4) overlap, B (5-9) appears after A
    left, D (1 frame, 6) stands still. Frame step 1; positions chosen so every value is easy to predict."""
    rows = [(f, 0, 0.5 * f, 0.0) for f in range(11)]
    rows += [(f, 1, 1.0 + f, 2.0) for f in range(4)]  # A: 1 m per sample along x
    rows += [(f, 2, 3.0, 1.0 * f) for f in range(2, 5)]  # C: 1 m per sample along y
    rows += [(f, 3, 10.0 - f, -2.0) for f in range(5, 10)]  # B
    rows += [(6, 4, 7.0, 7.0)]  # D
    df = pd.DataFrame(rows, columns=["frame", "ped", "x", "y"]).sort_values(["frame", "ped"])
    df.attrs["frame_step"] = 1
    return df


def test_toy_recording_slots_entry_exit_and_float_ratio():
    tracks = _toy_tracks()
    sample_dt = 0.4
    d = replay.build_replay(tracks, sample_dt, [0], time_slack=0.0)
    # A and C overlap, B reuses A's slot after A left, D fits in C's slot after C left: 2 slots
    assert d.n == 2
    rows = d.episode_rows(0)
    ids = d.ped[rows]
    assert ids[0].tolist() == [1, -1] and ids[2].tolist() == [1, 2] and ids[5].tolist() == [3, -1]
    assert ids[6].tolist() == [3, 4]
    np.testing.assert_array_equal(d.start[0], [0.0, 0.0])
    np.testing.assert_array_equal(d.goal[0], [5.0, 0.0])
    np.testing.assert_allclose(d.start_vel[0], [0.5 / sample_dt, 0.0])
    assert d.duration[0] == pytest.approx(4.0) and d.t_max[0] == pytest.approx(4.0)
    scene = make_box_scene(-1.0, -3.0, 11.0, 8.0)
    crowd = replay.ReplayCrowd(scene, d.n, 1, replay.ReplayParams(dt=0.05), data=d)
    crowd.reset([0], [np.random.default_rng(0)])
    states = []
    for k in range(8 * 11):
        if k:
            crowd.step([0], None)
        states.append((crowd.pos[0].copy(), crowd.vel[0].copy(), crowd.active[0].copy(), crowd.recorded_ids()[0]))
    pos = lambda k, s: states[k][0][s]
    # A: exact at samples, linear between, leaves after frame 3 and is held (inactive) at its last position
    np.testing.assert_array_equal(pos(16, 0), [3.0, 2.0])
    np.testing.assert_allclose(pos(19, 0), [3.0 + 3 / 8, 2.0], atol=1e-12)
    np.testing.assert_allclose(states[19][1][0], [1.0 / sample_dt, 0.0])
    assert states[24][2][0] and states[24][3][0] == 1 and not states[25][2][0]
    np.testing.assert_array_equal(pos(26, 0), [4.0, 2.0])
    # B appears at frame 5 in slot 0: during the preceding sample interval it approaches along its first
    # velocity (−1 m per sample in x), inactive, so the step into its first sample is its forward difference
    assert not states[39][2][0] and states[40][2][0] and states[40][3][0] == 3
    np.testing.assert_allclose(pos(36, 0), [5.0 + 0.5, -2.0], atol=1e-12)
    np.testing.assert_allclose((pos(40, 0) - pos(39, 0)) / 0.05, [-1.0 / sample_dt, 0.0], atol=1e-9)
    # D: a single-row track is present at its one sample only, at velocity 0
    assert [k for k in range(len(states)) if states[k][3][1] == 4] == [48]
    np.testing.assert_array_equal(states[48][1][1], [0.0, 0.0])
    # the target itself never appears
    assert all(0 not in s[3] for s in states)
    # a sample interval that is not a multiple of the pedestrian step (ETH: 0.667 s) interpolates by time
    d2 = replay.build_replay(tracks, 0.07, [0], time_slack=0.0)
    crowd2 = replay.ReplayCrowd(scene, d2.n, 1, replay.ReplayParams(dt=0.05), data=d2)
    crowd2.reset([0], [np.random.default_rng(0)])
    for k in range(8):  # A is recorded at t = 0, 0.07, 0.14, 0.21 s; B's first sample is t = 0.35 s (k = 7)
        if k:
            crowd2.step([0], None)
        t = k * 0.05
        assert crowd2.active[0, 0] == (t <= 0.21 or k == 7)
        if t <= 0.21:
            np.testing.assert_allclose(crowd2.pos[0, 0], [1.0 + t / 0.07, 2.0], rtol=0, atol=1e-9)
    assert crowd2.recorded_ids()[0].tolist() == [3, -1]
    np.testing.assert_allclose(crowd2.pos[0, 0], [5.0, -2.0], rtol=0, atol=1e-9)


def test_goed_replay_episodes_match_27a2fd9(root):
    """The point mass in GOED replay, against episodes recorded with 27a2fd9 (tests/envs/test_golden.py)."""
    from tests.envs.test_golden import check_case

    check_case("pm_zara_replay", root)
