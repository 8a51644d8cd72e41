"""Seeded episodes of the current simulator against episodes recorded with 27a2fd9 (the numpy simulator before
the compiled core), ``tests/data/golden_sim_27a2fd9.npz``, written by ``tools/golden_sim.py`` (its docstring
has the command). The cases cover the FMWR among social-force walkers that see it (the ppo_fast training env)
and blind ones, and the point mass among random walkers and social-force walkers, with wall and pedestrian
collisions, time-outs and resets. The kernels sum in a different order than numpy did, so states agree to
rounding, not to the bit (measured: ≤ 7e-14 m over these episodes); the tolerance is 1e-9."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))
import golden_sim

REF = np.load(ROOT / "tests" / "data" / "golden_sim_27a2fd9.npz")


def check_case(name: str, root=None) -> None:
    new = golden_sim.run_case(name, root)
    for key, val in new.items():
        ref = REF[f"{name}/{key}"]
        assert val.shape == ref.shape, key
        if key == "outcome":
            np.testing.assert_array_equal(val, ref, err_msg=key)
        else:
            np.testing.assert_allclose(val, ref, rtol=0, atol=1e-9, err_msg=f"{name}: {key}")


@pytest.mark.parametrize("name", [c for c in golden_sim.CASES if c not in golden_sim.NEEDS_ROOT])
def test_episodes_match_27a2fd9(name):
    check_case(name)
