"""Same seed, same bits: two trainings with collector worker processes write identical policy files."""

from __future__ import annotations

import hashlib
import io

import pytest
import torch

from idc import checkpoint
from idc.config import load_config
from idc.stages import rl_setup
from idc.stages.sections import train_scenes


def _train(root, collector: str) -> dict[str, str]:
    """A DAgger warm start and two PPO iterations collected by ``collector``; sha256 of what they write."""
    cfg = load_config([f"paths.root={root}", "tracking.enabled=false", "reward.social=false", "algo=ppo_fast",
                       "profile=quick", f"rl.collector={collector}", "algo.num_envs=4", "algo.frames_per_batch=40",
                       "algo.eval_episodes=2", "algo.max_iterations=2", "env.t_max=4", "rl.bc_frames=40",
                       "rl.bc_rounds=2", "rl.bc_epochs=1", "rl.critic_warmup=1"])
    tr = rl_setup.make_trainer(cfg, scenes=train_scenes(cfg))
    try:
        tr.evaluate_warm_start()
        while tr.should_stop() is None:
            tr.iterate()
    finally:
        tr.close()
    tr.save_policy(root / "policy.pt", which="last")
    tr.checkpoint(root / "checkpoint.pt")
    ck = checkpoint.load(root / "checkpoint.pt", "trainer")
    # checkpoint.pt also records the curves, whose wall-clock columns (fps, wall_s) differ from run to run
    state = {"tensors": ck.tensors,
             **{k: ck.state[k] for k in ("optimizer", "torch_rng", "env", "iteration", "frames")}}
    return {"policy.pt": hashlib.sha256((root / "policy.pt").read_bytes()).hexdigest(),
            "threads": str(torch.get_num_threads()),
            "state": hashlib.sha256(_bytes(state)).hexdigest()}


def _bytes(obj) -> bytes:
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


@pytest.mark.slow
def test_two_same_seed_trainings_with_worker_processes_are_identical(tmp_path):
    runs = []
    for k in range(2):
        (tmp_path / str(k)).mkdir()
        runs.append(_train(tmp_path / str(k), "multisync"))
    assert runs[0] == runs[1]
    assert runs[0]["threads"] == "1"  # the collector's start and shutdown leave the trainer's thread count
