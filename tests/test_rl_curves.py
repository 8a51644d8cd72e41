"""tools/rl_curves.py: a run's learning curve from curves.csv, and its one-line errors."""

from __future__ import annotations

import importlib.util

import pandas as pd

from tests.conftest import REPO

spec = importlib.util.spec_from_file_location("rl_curves", REPO / "tools" / "rl_curves.py")
rc = importlib.util.module_from_spec(spec)
spec.loader.exec_module(rc)


def test_prints_every_nth_iteration_and_the_last(tmp_path, capsys):
    rows = [{"iteration": i, "frames": 3000 * i, "episodes": 5, "train_completion": i / 25, "train_collision": 0.1,
             "r_force": 0.01 * i, "eval_completion": float("nan") if i % 10 else 0.5, "eval_collision": 0.0,
             "eval_peak_acc": 0.3, "log_std": -3.0} for i in range(1, 26)]
    pd.DataFrame(rows).to_csv(tmp_path / "curves.csv", index=False)
    assert rc.main([str(tmp_path), "--every", "10"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].endswith("25 iterations")
    body = [ln.split(" | ") for ln in lines[2:]]
    assert [b[0] for b in body] == ["10", "20", "25"]
    assert body[0][1] == "30,000" and body[2][6] == "-"  # no evaluation at iteration 25


def test_a_folder_without_curves_is_one_line(tmp_path, capsys):
    assert rc.main([str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "neither curves.csv nor checkpoint.pt" in err[0]
