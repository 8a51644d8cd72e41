"""tools/paired_ablation.py: the paired table of two policies of one eval run, and its one-line errors."""

from __future__ import annotations

import importlib.util

import numpy as np
import pandas as pd

from tests.conftest import REPO

spec = importlib.util.spec_from_file_location("paired_ablation", REPO / "tools" / "paired_ablation.py")
pa = importlib.util.module_from_spec(spec)
spec.loader.exec_module(pa)


def _episodes(n=40, seed=0):
    rng = np.random.default_rng(seed)
    rows = []
    for ep in range(n):
        base = rng.uniform(0.3, 2.0)
        for pol, shift, goal in (("on", 0.3, ep % 4 != 0), ("off", 0.0, ep % 2 == 0)):
            d = base + shift
            rows.append({"policy": pol, "condition": "blind", "scene": "eth", "episode": ep,
                         "outcome": "goal" if goal else "collision", "min_distance": d + 0.61, "min_clearance": d,
                         "frac_clear_below_0.5": float(d < 0.5) * 0.1, "frac_clear_below_1.2": float(d < 1.2) * 0.3})
    return pd.DataFrame(rows)


def test_the_table_pairs_episodes_and_bounds_the_difference():
    df = _episodes()
    text = pa.table(df, "on", "off", resamples=500, seed=0)
    assert "### blind · eth (40 paired episodes)" in text
    row = next(line for line in text.splitlines() if line.startswith("| min centre distance"))
    diff = row.split("|")[4]
    assert diff.strip().startswith("+0.30 [+0.30, +0.30]")  # every pair differs by exactly +0.3 m
    comp = next(line for line in text.splitlines() if line.startswith("| completion"))
    # on reaches the goal in 30 of 40 episodes, off in 20; the p-value is the exact McNemar test of the pairs
    on, off = df[df.policy == "on"].outcome.eq("goal").to_numpy(), df[df.policy == "off"].outcome.eq("goal").to_numpy()
    p = pa.mcnemar_exact(int((on & ~off).sum()), int((~on & off).sum()))
    assert comp.split("|")[2].strip() == "75%" and comp.split("|")[3].strip() == "50%" and f"p = {p:.3g}" in comp
    assert pa.table(df, "on", "off", resamples=500, seed=0) == text  # seeded


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    path = tmp_path / "episodes.csv"
    _episodes().drop(columns=["min_clearance"]).to_csv(path, index=False)
    assert pa.main([str(path), "--on", "on", "--off", "off"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: {path}: no column min_clearance"]
    _episodes().to_csv(path, index=False)
    assert pa.main([str(path), "--on", "on", "--off", "nope"]) == 2
    assert "no episodes of policy 'nope'" in capsys.readouterr().err
    assert pa.main([str(tmp_path / "missing.csv"), "--on", "a", "--off", "b"]) == 2
    assert capsys.readouterr().err.strip() == f"error: {tmp_path / 'missing.csv'}: no such file"


def test_a_single_pair_has_a_degenerate_interval():
    text = pa.table(_episodes(n=1), "on", "off", resamples=100)
    assert "(1 paired episodes)" in text
