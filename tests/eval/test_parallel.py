"""Parallel evaluation gives exactly the sequential rows (only the measured decision times differ)."""

from __future__ import annotations

import pandas as pd
import pytest

from idc.config import load_config
from idc.eval import parallel, policies, runner
from idc.stages.sections import eval_scene_config


@pytest.mark.slow
def test_parallel_equals_sequential():
    cfg = load_config(["tracking.enabled=false", "profile=quick", "eval.scenes=[corridor]", "eval.repeats=4",
                       "eval.batch_size=2", "eval.policies=[goal_pd,social_force]"])
    specs = policies.resolve_specs(cfg)
    jobs = runner.plan_jobs(cfg, {"corridor": eval_scene_config(cfg, "corridor")}, specs)
    assert len(jobs) == 4
    seq = parallel.run_jobs(jobs, workers=1, show_progress=False)
    par = parallel.run_jobs(jobs, workers=2, show_progress=False)
    timing = [c for c in seq[0][0].row if c.startswith(("decision_ms", "decision_cpu"))]
    a = pd.DataFrame([r.row for res in seq for r in res]).drop(columns=timing)
    b = pd.DataFrame([r.row for res in par for r in res]).drop(columns=timing)
    assert len(a) == 8
    pd.testing.assert_frame_equal(a, b)
    for ra, rb in zip(seq, par):
        for x, y in zip(ra, rb):
            assert (x.trace is None) == (y.trace is None)
            if x.trace is not None:
                assert (x.trace["ped_pos"] == y.trace["ped_pos"]).all()
                assert (x.trace["pose"] == y.trace["pose"]).all()


def test_resolve_workers():
    assert parallel.resolve_workers(0, 100) == parallel.available_cores()
    assert parallel.resolve_workers(8, 3) == 3
    assert parallel.resolve_workers(1, 0) == 1
