"""How many bytes a stage writes, for the preflight's free-space check (:func:`idc.stages.preflight`).

Plumbing, like :mod:`idc.tracking`: an estimate can refuse a run on a small disk but cannot change a result,
so it is no DVC code dependency of the stages (tests/test_dvc_pipeline.py's ``PLUMBING``).
"""

from __future__ import annotations

#: Measured on the quick profile (docs/RESUME.md, "Before any work"): a file holding weights and their Adam
#: moments takes 12.3 bytes per parameter (policy.pt 919 447 B for 74 633 parameters; the irl checkpoint.pt
#: 12.5), one holding weights only 4.2 (reward.pt 153 805 B for 36 609); the GOED parquet 4.5 bytes per byte of
#: the scenes' track files (2 680 497 B from 598 kB); a stage's figures, tables, config and manifest are below
#: 0.2 MB (rl 0.15 MB, irl 0.05 MB, goed 0.06 MB). The estimate rounds these up and doubles the total.
BYTES_PER_PARAM_WITH_OPTIMIZER = 13
BYTES_PER_PARAM = 5
GOED_PER_TRACK_BYTE = 5
#: ``idc eval`` on the quick profile (7.5 MB for 2 cells x 7 policies x 3 episodes): the four figures of a
#: cell (trajectories, velocities, accelerations, distances) 1.39 MB at most, a policy's torque and close-up
#: figures in a cell 0.25 MB, a policy's GIF 0.34 MB at eval.gif_dt = 1 s (frames scale with 1 / gif_dt),
#: episodes.csv 0.42 kB per episode and summary.csv 1.2 kB per (cell, policy)
EVAL_CELL_FIGURES_BYTES = 1_400_000
EVAL_POLICY_FIGURES_BYTES = 250_000
EVAL_GIF_BYTES_PER_SECOND = 350_000  # times 1 / eval.gif_dt
EVAL_EPISODE_BYTES = 1_000
EVAL_CELL_POLICY_BYTES = 2_000
CURVE_ROW_BYTES = 1_000  # a curves.csv row and its copy in the checkpoint's JSON (measured 0.35 kB + 0.3 kB)
FIXED_BYTES = 1_000_000  # figures, tables, config.yaml, manifest.json, run.json
#: the other stages (sim, fetch, sweep reports, rl compare): their tables and figures (fetch: 1.5 MB of data)
TABLES_BYTES = 8_000_000
MARGIN = 2.0


def mlp_params(sizes: list[int]) -> int:
    """Parameters of a fully connected net with these layer widths (weights and biases)."""
    from itertools import pairwise

    return sum(a * b + b for a, b in pairwise(sizes))


def _actor_critic_params(obs: int, act: int, hidden) -> int:
    hidden = [int(h) for h in hidden]
    return mlp_params([obs, *hidden, 2 * act]) + mlp_params([obs, *hidden, 1])


def _policy_obs_dim() -> int:
    from idc.envs.observation import policy_layout

    return max(policy_layout(m).dim for m in ("idc", "adm"))  # the larger layout: an upper bound


def output_bytes(stage: str, cfg) -> int:
    """An upper estimate of the bytes ``stage`` writes with ``cfg`` (its outputs and its resume checkpoint),
    from the network shapes, the budget, the data size and the evaluation's cells, policies, episodes and
    figures (the measured rates above, times :data:`MARGIN`)."""
    if stage == "rl":
        n = _actor_critic_params(_policy_obs_dim(), 2, cfg.algo.hidden)
        files = 4 if cfg.rl.keep_best else 2  # policy.pt and checkpoint.pt (+ last.pt and the best iterate)
        need = files * BYTES_PER_PARAM_WITH_OPTIMIZER * n + CURVE_ROW_BYTES * cfg.algo.max_iterations + FIXED_BYTES
    elif stage == "irl":
        from idc.envs.observation import reward_input_layout

        reward = mlp_params([reward_input_layout(bool(cfg.irl.memory)).dim, *cfg.irl.hidden, 1])
        learner = _actor_critic_params(_policy_obs_dim(), 2, cfg.irl.policy_hidden)
        need = (BYTES_PER_PARAM * reward + BYTES_PER_PARAM_WITH_OPTIMIZER * (reward + learner)
                + 2 * CURVE_ROW_BYTES * cfg.irl.rounds + FIXED_BYTES)
    elif stage == "goed":
        from idc.data.ethucy import SCENE_FILES
        from idc.data.tracks import raw_dir

        raw = raw_dir(cfg.paths.data)
        tracks = sum((raw / SCENE_FILES[s]).stat().st_size for s in cfg.goed.scenes
                     if s in SCENE_FILES and (raw / SCENE_FILES[s]).is_file())
        need = GOED_PER_TRACK_BYTE * tracks + FIXED_BYTES
    elif stage == "eval":
        e = cfg.eval
        cells, policies = len(e.conditions) * len(e.scenes), len(e.policies)
        per_policy = EVAL_POLICY_FIGURES_BYTES + (EVAL_GIF_BYTES_PER_SECOND / max(e.gif_dt, 1e-3) if e.gif else 0)
        figures = cells * (EVAL_CELL_FIGURES_BYTES + policies * per_policy) if e.figures else 0
        rows = (cells + len(e.density)) * policies * (e.repeats * EVAL_EPISODE_BYTES + EVAL_CELL_POLICY_BYTES)
        need = figures + rows + FIXED_BYTES
    else:
        need = TABLES_BYTES
    return int(MARGIN * need)


