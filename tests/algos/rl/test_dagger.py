"""DAgger's per-state loss weights (idc.algos.rl.dagger; rl.bc_launch_time / rl.bc_launch_weight)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from idc.algos.rl.dagger import dagger
from idc.config import load_config
from idc.errors import IdcError


class _Clock:
    """B envs whose state is a constant 1 and whose episodes last 10 decisions of 0.1 s; the teacher says 1
    during the first 0.5 s and 0 after, so a constant student can only fit a (weighted) mean of the two."""

    obs_dim, act_dim = 1, 1

    def __init__(self, B: int = 3):
        self.B = B
        self.t = np.zeros(B)

    def reset(self, ids=None):
        self.t[slice(None) if ids is None else ids] = 0.0

    def observe(self):
        return np.ones((self.B, 1), np.float32)

    def step(self, a):
        self.t = self.t + 0.1
        end = self.t > 0.95
        return {"reward": np.zeros(self.B), "terminated": end, "truncated": np.zeros(self.B, bool),
                "outcome": np.where(end, 1, 0)}


def _teacher(s):
    return np.where(s.t < 0.45, 1.0, 0.0)[:, None]


def _fit(weight):
    torch.manual_seed(0)
    student = torch.nn.Linear(1, 1)
    sim = _Clock()
    sim.reset()
    dagger([sim], student, None, _teacher, rounds=1, steps=20, epochs=300, lr=0.05, gamma=0.9,
           generator=torch.Generator().manual_seed(0), batch=64, weight=weight)
    with torch.no_grad():
        return float(student(torch.ones(1, 1)))


def test_unweighted_dagger_fits_the_plain_mean_of_the_labels():
    assert _fit(None) == pytest.approx(0.5, abs=0.01)  # 5 of every 10 states are labelled 1


def test_launch_weight_pulls_the_fit_toward_the_early_states():
    w = 4.0  # (5 * 4 * 1 + 5 * 0) / (5 * 4 + 5) = 0.8
    assert _fit(lambda s: np.where(s.t < 0.45, w, 1.0)) == pytest.approx(0.8, abs=0.01)


def test_weights_of_one_give_the_unweighted_fit():
    assert _fit(lambda s: np.ones(s.B)) == pytest.approx(_fit(None), abs=1e-6)


@pytest.mark.parametrize("key,val", [("bc_launch_weight", "0"), ("bc_launch_weight", "nan"),
                                     ("bc_launch_time", "-1")])
def test_bad_launch_weighting_is_a_clear_error(tmp_path, key, val):
    with pytest.raises(IdcError, match=f"rl.{key}"):  # at load time, before any simulator is built
        load_config([f"paths.root={tmp_path}", "tracking.enabled=false", "rl.bc_frames=20",
                     "rl.bc_teacher=social_force", f"rl.{key}={val}"])
