"""DAgger warm start of the CIIRL learner (idc/algos/irl/bc.py) on hand-made tracks and a toy task."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
import torch

from idc.algos.irl import bc as irl_bc
from idc.algos.rl.dagger import dagger
from idc.config import load_config
from idc.envs import replay
from idc.envs.nav_core import NavSettings, NavSim
from idc.errors import ConfigError
from idc.models.policy import MeanNet
from idc.sim import point_mass
from idc.sim.fmwr import FMWRParams
from idc.sim.scene import make_box_scene

SAMPLE_DT = 0.4


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny MLPs: one intra-op thread is faster (and the machine is shared), as in training."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _tracks():
    """Target 0 walks a bent line with changing speed (frames 0–8); pedestrian 1 stands far away."""
    xy = [(0.0, 0.0), (0.4, 0.0), (0.9, 0.1), (1.5, 0.3), (2.0, 0.6), (2.4, 1.0), (2.6, 1.5), (2.7, 2.1),
          (2.7, 2.6)]
    rows = [(f, 0, x, y) for f, (x, y) in enumerate(xy)] + [(f, 1, 9.0, 9.0) for f in range(9)]
    df = pd.DataFrame(rows, columns=["frame", "ped", "x", "y"])
    df.attrs["frame_step"] = 1
    return df, np.array(xy)


def _sim(data, batch=2, v_max=1.5):
    s = NavSettings(mode="adm", batch_size=batch, control_dt=0.05, adm_decision_dt=0.4, goal_eps=0.05,
                    t_max=60.0)
    scene = make_box_scene(-2.0, -2.0, 11.0, 11.0)
    crowd = replay.ReplayCrowd(scene, data.n, batch, replay.ReplayParams(dt=0.05), data=data)
    robot = dataclasses.replace(FMWRParams(), radius=0.1)
    return NavSim(s, scene, crowd, robot, point_mass.PointMassParams(v_max=v_max, radius=0.1), seed=0)


def test_target_position_is_the_recorded_track_held_at_both_ends():
    tracks, xy = _tracks()
    d = replay.build_replay(tracks, SAMPLE_DT, [0, 1], time_slack=2.0)
    np.testing.assert_array_equal(d.target_position([0] * 9, np.arange(9)), xy)
    np.testing.assert_array_equal(d.target_position([0, 0, 1], [-3, 40, 5]), [xy[0], xy[-1], [9.0, 9.0]])
    assert d.target_offset.tolist() == [0, 9, 18]


def test_tracking_teacher_replays_the_expert_velocity_and_corrects_drift():
    tracks, xy = _tracks()
    d = replay.build_replay(tracks, SAMPLE_DT, [0], time_slack=2.0)
    sim = _sim(d)
    sim.reset()
    sim.q[1, :2] += [0.2, -0.3]  # env 1 starts off the track
    for j in range(len(xy) - 1):
        a = irl_bc.tracking_action(sim)
        # on the track: exactly the expert's forward-difference velocity of this sample interval
        np.testing.assert_allclose(a[0] * 1.5, (xy[j + 1] - xy[j]) / SAMPLE_DT, atol=1e-9)
        np.testing.assert_allclose(sim.q[0, :2], xy[j], atol=1e-9)
        # off the track: the command that lands on the next recorded sample
        np.testing.assert_allclose(a[1] * 1.5 * SAMPLE_DT, xy[j + 1] - sim.q[1, :2], atol=1e-9)
        sim.step(a)
        if j == 0:
            np.testing.assert_allclose(sim.q[1, :2], xy[1], atol=1e-9)  # back on the track after one decision
    assert sim.outcome.tolist() == [1, 1]  # both reach the goal = the track's last sample


def test_tracking_teacher_clips_and_heads_for_the_goal_past_the_track():
    tracks, xy = _tracks()
    d = replay.build_replay(tracks, SAMPLE_DT, [0], time_slack=5.0)
    sim = _sim(d, batch=1, v_max=0.5)  # too slow to keep up: clipped, lagging behind the track
    sim.reset()
    past = 0
    for _ in range(len(xy) + 4):
        a = irl_bc.tracking_action(sim)
        assert np.all(np.abs(a) <= 1.0)
        j = min(round(sim.t[0] / SAMPLE_DT) + 1, len(xy) - 1)  # the next recorded sample (held at the goal)
        np.testing.assert_allclose(a[0], np.clip((xy[j] - sim.q[0, :2]) / SAMPLE_DT / 0.5, -1, 1), atol=1e-9)
        past += int(sim.t[0] + SAMPLE_DT > (len(xy) - 1) * SAMPLE_DT + 1e-9)
        if sim.done[0]:
            break
        sim.step(a)
    assert np.abs(a).max() == 1.0 and past >= 3  # it saturated, and kept heading for the goal past the end
    assert np.hypot(*(sim.q[0, :2] - xy[-1])) < np.hypot(*(xy[-2] - xy[-1])) + 0.5


class _ToySim:
    """B point walkers in the plane, goal at the origin; the observation is the position. 'Expert':
    a = clip(−x / 0.4, −1, 1) (reach the origin in one decision when near). Episodes end within 0.05 m
    (outcome 1) or after 20 decisions (outcome 3)."""

    obs_dim = act_dim = 2

    def __init__(self, B, seed):
        self.B, self.rng = B, np.random.default_rng(seed)
        self.x = np.zeros((B, 2))
        self.k = np.zeros(B, int)
        self.outcome = np.zeros(B, np.int8)

    def reset(self, ids=None):
        ids = np.arange(self.B) if ids is None else np.asarray(ids)
        self.x[ids] = self.rng.uniform(-1.5, 1.5, (ids.size, 2))
        self.k[ids] = 0
        self.outcome[ids] = 0

    def observe(self):
        return self.x.astype(np.float32)

    def step(self, a):
        self.x = self.x + 0.4 * np.clip(a, -1, 1)
        self.k += 1
        reached = np.hypot(*self.x.T) < 0.05
        timeout = (self.k >= 20) & ~reached
        self.outcome[reached], self.outcome[timeout] = 1, 3
        return {"reward": np.where(reached, 0.0, -0.1), "terminated": reached, "truncated": timeout,
                "outcome": self.outcome.copy()}


def _teacher(sim):
    return np.clip(-sim.x / 0.4, -1.0, 1.0)


def _student_success(mean, seed=7):
    sim = _ToySim(64, seed)
    sim.reset()
    done = np.zeros(64, bool)
    for _ in range(20):
        with torch.no_grad():
            a = mean(torch.as_tensor(sim.observe())).double().numpy()
        out = sim.step(np.where(done[:, None], 0.0, a))
        done |= out["terminated"] | out["truncated"]
    return float(np.mean(sim.outcome == 1))


def test_dagger_teaches_a_student_the_teacher_on_a_toy_task():
    torch.manual_seed(0)
    mean = MeanNet(2, 2, (32, 32))
    critic = torch.nn.Sequential(torch.nn.Linear(2, 32), torch.nn.ReLU(), torch.nn.Linear(32, 1))
    before = _student_success(mean)
    x = torch.as_tensor(np.random.default_rng(3).uniform(-1.5, 1.5, (500, 2)), dtype=torch.float32)
    target = torch.clamp(-x / 0.4, -1, 1)
    with torch.no_grad():
        mse0 = float(((mean(x) - target) ** 2).mean())
    sims = [_ToySim(16, 1), _ToySim(8, 2)]
    for s in sims:
        s.reset()
    res = dagger(sims, mean, critic, _teacher, rounds=3, steps=10, epochs=30, lr=3e-3, gamma=0.9,
                 generator=torch.Generator().manual_seed(0), batch=64)
    with torch.no_grad():
        mse1 = float(((mean(x) - target) ** 2).mean())
    assert res["success_0"] == 1.0  # the teacher itself solves every episode
    assert res["frames"] == 3 * 240 and np.isfinite(res["value_mse"])
    assert mse1 < 0.1 * mse0 and mse1 < 0.02
    assert before < 0.2 and _student_success(mean) > 0.8


def test_dagger_fits_the_critic_to_discounted_returns():
    torch.manual_seed(1)
    mean = MeanNet(2, 2, (16,))
    critic = torch.nn.Sequential(torch.nn.Linear(2, 32), torch.nn.ReLU(), torch.nn.Linear(32, 1))
    sim = _ToySim(16, 4)
    sim.reset()
    dagger([sim], mean, critic, _teacher, rounds=1, steps=50, epochs=40, lr=3e-3, gamma=0.9,
           generator=torch.Generator().manual_seed(0), batch=128)
    # under the teacher an episode from x = (1.2, 0) takes 3 steps of -0.1 then reaches 0: V = -0.1(1 + 0.9)
    # (the reaching step itself pays 0); near the origin V = 0
    with torch.no_grad():
        far, near = critic(torch.tensor([[1.2, 0.0], [0.0, 0.01]])).squeeze(-1).tolist()
    assert far < -0.1 and abs(near) < 0.06


@pytest.mark.parametrize("key, value, match", [
    ("bc_rounds", -1, "irl.bc_rounds must be >= 0"),
    ("bc_frames", 0, "irl.bc_frames must be >= 1"),
    ("bc_epochs", 0, "irl.bc_epochs must be >= 1"),
    ("bc_lr", 0.0, "irl.bc_lr must be > 0"),
    ("bc_log_std", float("nan"), "irl.bc_log_std must be a finite number"),
])
def test_bc_config_errors(key, value, match):
    cfg = load_config(["profile=quick", "tracking.enabled=false", "irl.bc_rounds=2"])
    irl = dataclasses.replace(cfg.irl, **{key: value})
    with pytest.raises(ConfigError, match=match):
        irl_bc.check_bc_config(irl)


def test_bad_bc_key_stops_the_stage_before_any_work(tmp_path):
    from idc.stages import irl

    with pytest.raises(ConfigError, match="irl.bc_epochs"):  # refused when the config is composed
        irl.run(load_config([f"paths.root={tmp_path}", "tracking.enabled=false", "profile=quick",
                             "irl.bc_rounds=2", "irl.bc_epochs=0"]))
    assert not (tmp_path / "outputs").exists()


def test_bc_off_is_valid_whatever_the_other_keys():
    cfg = load_config(["profile=quick", "tracking.enabled=false", "irl.bc_rounds=0", "irl.bc_epochs=0"])
    irl_bc.check_bc_config(cfg.irl)


def test_goed_contact_off_lets_the_learner_pass_through_pedestrians():
    """``irl.goed_contact=false``: the tracking teacher walks through a pedestrian standing on its track and
    reaches the goal; with contact (the default) the same walk ends in a collision."""
    from idc.algos.irl.ciirl import goed_contact

    tracks, xy = _tracks()
    tracks.loc[tracks["ped"] == 1, ["x", "y"]] = xy[4]  # pedestrian 1 stands on the target's track
    d = replay.build_replay(tracks, SAMPLE_DT, [0], time_slack=2.0)
    outcomes = {}
    for contact in (True, False):
        cfg = load_config([f"irl.goed_contact={str(contact).lower()}"])
        sim = goed_contact(_sim(d, batch=1), cfg)
        sim.reset()
        while not sim.done[0]:
            sim.step(irl_bc.tracking_action(sim))
        outcomes[contact] = int(sim.outcome[0])
    assert outcomes == {True: 2, False: 1}
