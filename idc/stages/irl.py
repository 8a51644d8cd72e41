"""``idc irl train``: learn the social reward R_θ (MODEL.md §8; estimator ``irl.estimator``), and
``idc irl score PATH``: its paired AUC on any ETH/UCY file against two no-learning heuristics.

Inputs: ``data/goed/goed.parquet`` (``idc goed build``) and the fetched ZARA tracks (GOED-replay envs).
Outputs under ``outputs/irl/<scene>/`` (``<scene>`` = the TE scene, ``scene=eth`` by default):

* ``reward.pt`` — :func:`idc.models.reward_net.save_reward` with the resolved config and, in ``extra``, the
  feature layout (:data:`idc.envs.observation.SOCIAL_LAYOUT`), rounds done and headline metrics;
* ``curves.csv`` — one row per round (0 = the untrained policy, the monitor's baseline; 1 … ``irl.rounds``):
  both normalised reward losses, raw L_sq, mean expert and policy reward, learner success/collision rates,
  A2C losses, the MaxEnt surrogate loss, held-out AUC, seconds spent in forward RL / sampling / reward update;
  row 1 also carries the DAgger warm start's figures (``bc_*``, ``time_bc``; ``irl.bc_rounds`` > 0,
  :mod:`idc.algos.irl.bc`), which runs once after round 0 (the untrained baseline) and before round 1;
* ``metrics.json`` — final and best losses, held-out AUC (overall and per perturbation), timings, and per
  val scene (and pooled, ``all``) the paired AUC of R_θ beside the two no-learning heuristics and the margin
  over the better one (``val_<scene>_<reward|goal|goal_walk|margin>_<auc key>``, :func:`val_comparison`);
* ``fig_reward_loss.png`` — the paper's Fig. 5: L̃ on GOED-replay and on the TE per round;
* ``config.yaml``; ``checkpoint.pt`` — everything a resume needs, written atomically every
  ``irl.checkpoint_every`` rounds and at the end.

``irl.resume=true`` continues from ``checkpoint.pt`` (it must come from the same IRL settings and the same
GOED and track files, :mod:`idc.resume`; ``irl.rounds`` may grow). A non-finite loss stops the run with one line naming the round; the last good checkpoint stays.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from idc import io
from idc.config import Config, IrlConfig, to_dict, to_yaml
from idc.errors import IdcError
from idc.stages import StageResult, preflight

CHECKPOINT_KIND = "irl_state"  # the idc.checkpoint kind of checkpoint.pt
#: IRL keys that may differ between a checkpoint and the run resuming it
_RESUME_FREE = {"rounds", "resume", "checkpoint_every", "auc_max_rows", "reward_path", "score_dt"}
#: The sections of the whole config a resume compares besides :func:`_irl_settings` (docs/RESUME.md): the
#: learner's scene, crowd, env, robot and reward (:func:`idc.algos.irl.ciirl.learner_config` starts from them), and
#: the sampling intervals of the data
_RESUME_COMPARED = ("scene.*", "crowd.*", "env.*", "robot.*", "reward.*", "data.dt.*")


class IrlDivergedError(IdcError):
    """A loss or gradient became NaN/inf; the run stopped and the last good checkpoint was kept."""


def irl_dir(cfg: Config) -> Path:
    return Path(cfg.paths.outputs) / "irl" / cfg.scene.name


def load_goed(cfg: Config):
    import pandas as pd

    from idc.stages.goed import goed_dir

    path = goed_dir(cfg) / "goed.parquet"
    if not path.is_file():
        raise IdcError(f"{path}: no GOED; run `idc goed build` first")
    io.verify_unit(path.parent, need=[path.name])  # not a GOED beside another build's files
    df = pd.read_parquet(path)
    missing = {"episode", "step", "split", "scene", "action_vx", "action_vy",
               *(f"f{i:02d}" for i in range(24))} - set(df.columns)
    if missing:
        raise IdcError(f"{path}: GOED lacks columns {sorted(missing)}; rebuild it with `idc goed build`")
    if not (df["split"] == "train").any():
        raise IdcError(f"{path}: GOED has no training rows")
    return df


# --------------------------------------------------------------------------------------------- checkpoint
def _irl_settings(cfg: Config) -> dict:
    d = to_dict(cfg)
    return {"seed": d["seed"], "scene": d["scene"]["name"], "goed": d["goed"],
            "irl": {k: v for k, v in d["irl"].items() if k not in _RESUME_FREE}}


def _is_weights(v) -> bool:
    import torch

    return isinstance(v, dict) and bool(v) and all(isinstance(k, str) and isinstance(t, torch.Tensor)
                                                   for k, t in v.items())


def _split_state(st: dict) -> tuple[dict, dict]:
    """``(tensors, rest)`` of an IrlState dict: the networks' state dicts (top level, e.g. ``net``, and one
    level down, e.g. ``frl`` -> ``frl.actor``) become the checkpoint's weights (checked finite on load)."""
    tensors, rest = {}, {}
    for k, v in st.items():
        if _is_weights(v):
            tensors[k] = v
        elif isinstance(v, dict) and any(_is_weights(x) for x in v.values()):
            tensors.update({f"{k}.{j}": x for j, x in v.items() if _is_weights(x)})
            rest[k] = {j: x for j, x in v.items() if not _is_weights(x)}
        else:
            rest[k] = v
    return tensors, rest


def _join_state(tensors: dict, rest: dict) -> dict:
    st = {k: (dict(v) if isinstance(v, dict) else v) for k, v in rest.items()}
    for name, v in tensors.items():
        if "." in name:
            k, j = name.split(".", 1)
            st.setdefault(k, {})[j] = v
        else:
            st[name] = v
    return st


def inputs(cfg) -> dict[str, Path]:
    """The input files ``idc irl train`` reads: the GOED and the tracks of its GOED-replay scenes."""
    from idc import resume
    from idc.stages.goed import goed_dir

    return {"goed": goed_dir(cfg) / "goed.parquet", **resume.data_files(cfg, cfg.goed.scenes)}


def _save_checkpoint(path: Path, state, rows: list[dict], cfg: Config, record: dict | None = None) -> None:
    """``checkpoint.pt``: an :mod:`idc.checkpoint` of kind ``irl_state`` (the IrlState's networks as tensors,
    the rest of its state, the curve rows and the input files' record (:func:`idc.resume.input_record`) as
    state, the resume settings as meta, the run's config)."""
    from idc import checkpoint

    tensors, rest = _split_state(state.state_dict())
    checkpoint.save(path, "irl_state", meta={"settings": _irl_settings(cfg)}, tensors=tensors,
                    state={"state": rest, "rows": rows, **({"inputs": record} if record is not None else {})},
                    config={"run": json.dumps(to_dict(cfg))})


def _load_checkpoint(path: Path, state, cfg: Config) -> list[dict]:
    from idc import checkpoint

    c = checkpoint.load(path, "irl_state")
    if "settings" not in c.meta or not isinstance(c.state.get("state"), dict) or "rows" not in c.state:
        raise checkpoint.CorruptCheckpointError(f"{path}: IRL checkpoint lacks its settings, state or rows")
    payload = {"settings": c.meta["settings"], "state": _join_state(c.tensors, c.state["state"]),
               "rows": c.state["rows"], **({"config": c.config["run"]} if "run" in c.config else {})}
    import fnmatch

    from idc import resume
    from idc.config import changed_keys

    saved, now = payload["settings"], _irl_settings(cfg)
    if isinstance(saved, dict) and isinstance(saved.get("irl"), dict):  # settings added since: their defaults
        added = {k: v for k, v in to_dict(IrlConfig()).items() if k not in saved["irl"] and k not in _RESUME_FREE}
        saved = {**saved, "irl": {**added, **saved["irl"]}}
    if not isinstance(saved, dict):
        raise checkpoint.CorruptCheckpointError(f"{path}: IRL checkpoint's settings are not a mapping")
    changes = resume.describe_keys(changed_keys(saved, now), saved, now)
    if "config" in payload:  # checkpoints since the whole config was recorded: the learner's env too
        run_saved, run_now = json.loads(payload["config"]), to_dict(cfg)
        diff = [k for k in changed_keys(run_saved, run_now)
                if any(fnmatch.fnmatchcase(k, pat) for pat in _RESUME_COMPARED)]
        changes += resume.describe_keys(diff, run_saved, run_now)
    files = resume.changed_inputs(c.state["inputs"], resume.input_record(inputs(cfg))) \
        if isinstance(c.state.get("inputs"), dict) else []
    resume.check(path, config_changes=changes, input_changes=files,
                 may_change="irl.rounds, irl.checkpoint_every and the keys of other stages")
    try:
        state.load_state_dict(payload["state"])
    except (RuntimeError, ValueError, KeyError, TypeError) as exc:
        raise checkpoint.MismatchError(f"{path}: IRL state does not fit this config "
                                       f"({checkpoint.first_line(exc)})") from None
    return list(payload["rows"])[: state.round]


# --------------------------------------------------------------------------------------------- figure
def plot_reward_loss(path: Path, rows: list[dict]) -> Path:
    """Fig. 5 style: normalised reward loss on GOED-replay and on the TE against the IRL round."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in rows if math.isfinite(r["loss_goed"])]  # rounds with an env phase
    k = np.array([r["round"] for r in rows])
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    from idc.report.plots import curve_marker

    marker = curve_marker(len(k))
    ax.plot(k, [r["loss_goed"] for r in rows], lw=1.6, marker=marker, ms=4, label="interaction with the GOED (E_G)")
    ax.plot(k, [r["loss_te"] for r in rows], lw=1.6, marker=marker, ms=4, label="training environment (TE)")
    ax.axhline(0.1, ls="--", lw=0.9, color="0.4")
    ax.text(k[0], 0.1, " acceptance 0.1", va="bottom", fontsize=8, color="0.3")
    ax.set_xlabel("IRL round")
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.set_ylabel("normalised reward loss  L_sq(k) / L_sq(0)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    out = io.save_figure(fig, path)
    plt.close(fig)
    return out


# --------------------------------------------------------------------------------------------- train
def _finite(d: dict) -> dict:
    return {k: float(v) for k, v in d.items() if isinstance(v, (int, float)) and not isinstance(v, bool)
            and math.isfinite(float(v))}


def _metrics(rows: list[dict], auc: dict, wall: float) -> dict:
    last = rows[-1]  # the last round always has an env phase (ciirl.env_round)
    trained = [r for r in rows if r["round"] > 0]
    rows = [r for r in rows if math.isfinite(r["loss_goed"])]  # the monitor's rounds
    per_round = np.mean([r["time_rl"] + r["time_sample"] + r["time_reward"] for r in trained]) if trained else 0.0
    m = {
        "rounds": int(last["round"]),
        "loss_goed": last["loss_goed"], "loss_te": last["loss_te"],
        "loss_goed_min": float(min(r["loss_goed"] for r in rows)),
        "loss_te_min": float(min(r["loss_te"] for r in rows)),
        "l_sq_goed_0": rows[0]["l_sq_goed"], "l_sq_te_0": rows[0]["l_sq_te"],
        "l_sq_goed": last["l_sq_goed"], "l_sq_te": last["l_sq_te"],
        "l_sq_plugin_goed": last.get("l_sq_plugin_goed", math.nan),
        "l_sq_plugin_te": last.get("l_sq_plugin_te", math.nan),
        "reward_expert": last["reward_expert"], "reward_policy": last["reward_policy"],
        "success_goed": last["success_goed"], "success_te": last["success_te"],
        "collision_goed": last["collision_goed"], "collision_te": last["collision_te"],
        **{f"heldout_{k.replace('/', '_')}": v for k, v in auc.items()},
        "wall_seconds": wall,
        "seconds_per_round": float(per_round),
    }
    for part in ("rl", "sample", "reward"):
        m[f"seconds_per_round_{part}"] = float(np.mean([r[f"time_{part}"] for r in trained])) if trained else 0.0
    warm = next((r for r in rows if "time_bc" in r), None)  # the DAgger warm start (irl.bc_rounds > 0)
    if warm is not None:
        m.update({k: float(v) for k, v in warm.items() if k.startswith("bc_") or k == "time_bc"})
        m["loss_goed_after_warm_start"] = warm["loss_goed"]
        m["loss_te_after_warm_start"] = warm["loss_te"]
    return m


def _write_curves(dest: Path, rows: list[dict]) -> None:
    """``curves.csv`` (what each round computed) and its sidecar ``timings.csv`` (the seconds each round took)."""
    import pandas as pd

    curves = pd.DataFrame(rows)
    timing_cols = [c for c in curves.columns if io.is_timing(c)]
    io.write_csv(dest / "curves.csv", curves.drop(columns=timing_cols))
    io.write_csv(dest / "timings.csv", curves[["round", *timing_cols]])


def _train(cfg: Config, state, envs, expert_feats, expert_hist, val, rows: list[dict], ckpt: Path,
           mlrun, transitions=None, record: dict | None = None) -> list[dict]:
    """The round loop with its progress bar, per-round MLflow metrics and atomic checkpoints."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from idc.algos.irl import ciirl
    from idc.algos.irl import eval as irl_eval
    from idc.algos.irl.maxent import NonFiniteError

    irl, net = cfg.irl, state.net
    last_good = rows[-1]["round"] if rows else None
    with Progress(TextColumn("[bold]irl[/bold] {task.description}"), BarColumn(),
                  TextColumn("{task.completed}/{task.total} rounds"), TextColumn("{task.fields[stats]}"),
                  TimeElapsedColumn(), TimeRemainingColumn(), transient=True) as progress:
        task = progress.add_task(cfg.scene.name, total=irl.rounds + 1, completed=state.round, stats="")
        while state.round <= irl.rounds:
            k = state.round
            bc: dict = {}
            if k == 1 and irl.bc_rounds > 0:  # warm start after round 0's baseline, before round 1's RL
                from idc.algos.irl import bc as irl_bc

                t_bc = time.perf_counter()
                bc = irl_bc.warm_start(state.frl, cfg, ciirl.reward_fn(net), progress=lambda r, ok, mse: progress.update(
                    task, stats=f"warm start: DAgger round {r + 1}/{irl.bc_rounds}, success {ok:.0%}, mse {mse:.3f}"),
                    goed=envs.goed)
                bc["time_bc"] = time.perf_counter() - t_bc
            try:
                row = ciirl.irl_round(state, envs, expert_feats, expert_hist, irl, cfg.seed, transitions)
                row.update(bc)
            except NonFiniteError as exc:
                kept = f"last good checkpoint {ckpt} (round {last_good})" if last_good is not None else \
                    "no checkpoint was written yet"
                raise IrlDivergedError(f"irl: non-finite loss at round {k} ({exc}); stopped; {kept}") from None
            auc = irl_eval.heldout_auc(net, val, cfg.data.dt, max_rows=irl.auc_max_rows, seed=cfg.seed) \
                if len(val) else {}
            row["heldout_auc"] = auc.get("auc", math.nan)
            row["heldout_auc_balanced"] = auc.get("auc/balanced", math.nan)
            for scene, part in val.groupby("scene") if len(val) else ():  # the acceptance is per scene
                row[f"heldout_auc_{scene}"] = irl_eval.heldout_auc(net, part, cfg.data.dt)["auc"]
            rows.append(row)
            mlrun.log_metrics({f"irl/{n}": v for n, v in _finite(row).items() if n != "round"}, step=k)
            progress.update(task, completed=state.round, stats=(
                f"GOED {row['loss_goed']:.3f}  TE {row['loss_te']:.3f}  AUC {row['heldout_auc']:.2f}  "
                f"success {row['success_goed']:.0%}"))
            if state.round % max(1, irl.checkpoint_every) == 0 or state.round > irl.rounds:
                _save_checkpoint(ckpt, state, rows, cfg, record)  # in place; curves.csv is written with the outputs
                io.note_kept(f"{ckpt} (round {k}; continue with irl.resume=true)")
                last_good = k
    return rows


#: the config sections that determine the reward (the stage's params in dvc.yaml): what reward.pt records
REWARD_CONFIG_KEYS = ("seed", "scene", "crowd", "robot", "env", "irl", "goed")


def reward_config(cfg: Config) -> dict:
    """The part of the resolved config that determines the reward: :data:`REWARD_CONFIG_KEYS` and
    ``data.dt``, without ``irl.resume`` and ``irl.checkpoint_every``. Keys of later stages (``reward.*``,
    ``eval.*``), paths and the profile's name are left out,
    so the same IRL settings give the same file wherever and whatever for."""
    d = to_dict(cfg)
    out = {**{k: d[k] for k in REWARD_CONFIG_KEYS}, "data": {"dt": d["data"]["dt"]}}
    # how the run was called, not what it computed: a resumed run's file is the uninterrupted run's
    out["irl"] = {k: v for k, v in out["irl"].items() if k not in ("resume", "checkpoint_every")}
    return out


def run(cfg: Config) -> StageResult:
    """Train, with one MLflow run open for the whole stage."""
    from idc import tracking

    with tracking.start_run(cfg, "irl", run_name=f"irl-{cfg.scene.name}", system_metrics=True) as mlrun:
        return _run(cfg, mlrun)


def _run(cfg: Config, mlrun) -> StageResult:
    import torch

    from idc import tracking
    from idc.algos.irl import ciirl
    from idc.algos.irl import eval as irl_eval
    from idc.algos.irl.reward_loss import RewardLossMonitor
    from idc.algos.rl.trainer import setup_runtime
    from idc.envs.observation import normalise_reward_input, reward_input_layout
    from idc.models.reward_net import RewardNet, make_reward_optimizer, save_reward
    from idc.stages.algo_params import learner_params
    from idc.stages.goed import goed_dir

    irl = cfg.irl
    if irl.rounds < 1:
        raise IdcError(f"irl.rounds must be >= 1, got {irl.rounds}")
    from idc.algos.irl.bc import check_bc_config
    from idc.stages.sections import goed_replay_configs

    check_bc_config(irl)
    ciirl.check_estimator_config(irl)
    setup_runtime()
    dest = irl_dir(cfg)
    ckpt = dest / "checkpoint.pt"
    goed = load_goed(cfg)
    from idc import resume

    record = resume.input_record(inputs(cfg))  # the files this run reads, for the resume check
    preflight(dest, "irl", cfg)
    mlrun.log_dataset("goed", goed_dir(cfg) / "goed.parquet", "training", df=goed)
    mlrun.tag_goed_run(goed_dir(cfg) / "goed.parquet")  # lineage: the GOED run that wrote it
    train, val = goed[goed["split"] == "train"], goed[goed["split"] == "val"]
    expert_np, expert_hist = ciirl.expert_arrays(train, max_steps=irl.sample_max_steps)
    layout = reward_input_layout(bool(irl.memory))
    if irl.memory:  # B_E as the reward reads it: every expert successor σ_{t+1} with its v_t (conditional only)
        from idc.algos.irl.conditional import expert_transitions

        tr_all = expert_transitions(train, cfg.data.dt, memory=True)
        expert_np = normalise_reward_input(tr_all.next_input(np.arange(len(tr_all))), layout)
    expert_feats = torch.as_tensor(expert_np, dtype=torch.float32)

    torch.manual_seed(cfg.seed)  # the collectors' action sampling draws from the global torch RNG
    net = RewardNet(layout.names, layout.version, hidden_sizes=irl.hidden, seed=cfg.seed)
    with torch.no_grad():
        net.g[-1].bias.fill_(float(irl.reward_init_bias))
    learner = learner_params(cfg)  # the forward RL's typed parameters (idc.stages.algo_params)
    state = ciirl.IrlState(net=net, opt=make_reward_optimizer(net, irl.lr, irl.weight_decay),
                           frl=ciirl.make_forward_rl(learner, seed=cfg.seed + 1), monitor=RewardLossMonitor(),
                           generator=torch.Generator().manual_seed(int(cfg.seed)))
    transitions = None
    if irl.estimator == "conditional":  # one-step GCL: expert transitions and the sampling policy q_phi
        from idc.algos.irl.conditional import SamplingPolicy, expert_transitions

        transitions = expert_transitions(train, cfg.data.dt, memory=bool(irl.memory))
        state.sampler = SamplingPolicy(init_std=irl.sampler_init_std, min_std=irl.sampler_min_std,
                                       max_std=irl.sampler_max_std, seed=cfg.seed + 3)
        state.sampler_opt = torch.optim.Adam(state.sampler.parameters(), lr=irl.sampler_lr)
    rows: list[dict] = []
    if irl.resume:
        if not ckpt.is_file():
            raise IdcError(f"{ckpt}: irl.resume=true but there is no checkpoint to resume from")
        rows = _load_checkpoint(ckpt, state, cfg)
    goed = goed_replay_configs(cfg)
    envs = ciirl.make_irl_envs(cfg, ciirl.reward_fn(net), workers=int(irl.workers), goed=goed)
    first_round = state.round
    t_start = time.perf_counter()
    threads = torch.get_num_threads()
    try:
        if irl.torch_threads > 0:
            torch.set_num_threads(int(irl.torch_threads))
        rows = _train(cfg, state, envs, expert_feats, expert_hist, val, rows, ckpt, mlrun, transitions, record)
    finally:
        envs.close()
        torch.set_num_threads(threads)
    wall = time.perf_counter() - t_start
    auc = irl_eval.heldout_auc(net, val, cfg.data.dt, max_rows=irl.auc_max_rows, seed=cfg.seed) \
        if len(val) else {"auc": math.nan}
    metrics = _metrics(rows, auc, wall)
    if len(val):  # R_theta against the two no-learning heuristics on the same val pairs, per scene
        metrics.update(val_comparison(net, val, cfg.data.dt))
    if len(val):  # the monitor's floor: held-out real pedestrians scored like the learner
        ref = ciirl.expert_reference_l_sq(val, expert_hist, irl.monitor_estimator, irl.sample_max_steps)
        metrics["expert_l_sq_val"] = ref
        metrics["expert_loss_val"] = ref / rows[0]["l_sq_goed"] if rows[0]["l_sq_goed"] > 0 else math.nan
    metrics["monitor_estimator"] = irl.monitor_estimator
    # content files hold what determines them; the timings go to the sidecars run.json and timings.csv
    content, timings = io.split_timings(metrics)
    # one unit: the resume checkpoint (updated in place) and `idc irl score`'s scores/ carry over
    unit = io.stage_output(dest, "irl", keep=("checkpoint.pt", "scores"))
    save_reward(unit.path / "reward.pt", net, config=reward_config(cfg), extra={
        "layout": layout.to_dict(), "rounds": metrics["rounds"], "stage": "irl"})
    _write_curves(unit.path, rows)
    io.write_json(unit.path / "metrics.json", content)
    io.write_json(unit.path / "headline.json",
                  {k: content.get(k) for k in ("loss_goed", "loss_te", "heldout_auc")})
    io.write_text(unit.path / "config.yaml", to_yaml(cfg))
    plot_reward_loss(unit.path / "fig_reward_loss.png", rows)
    unit.commit()
    # the rounds this call ran: a per-call count, in the run record (metrics.json holds what the run computed)
    tracking.write_run_record(dest, mlrun, "irl", reward_sha256=tracking.file_sha256(dest / "reward.pt"),
                              timings=timings, rounds_this_call=state.round - first_round)
    fig = dest / "fig_reward_loss.png"
    # logged at its last round, whose curve values MLflow links to the model; the summaries linked after
    mlrun.log_model(net, f"reward-{cfg.scene.name}", np.zeros((2, layout.dim), np.float32), kind="reward",
                    step=metrics["rounds"])
    mlrun.log_metrics({f"summary/irl/{k}": v for k, v in _finite(metrics).items()}, step=metrics["rounds"],
                      model="reward", dataset="goed")
    mlrun.log_artifacts(dest)
    per_scene = "; ".join(
        f"{sc} {metrics[f'val_{sc}_reward_auc']:.3f} (heuristics {metrics[f'val_{sc}_goal_auc']:.3f} / "
        f"{metrics[f'val_{sc}_goal_walk_auc']:.3f})" for sc in sorted(val["scene"].unique())
        if f"val_{sc}_reward_auc" in metrics) if len(val) else ""
    msg = (f"idc irl train: {metrics['rounds']} rounds in {wall:.0f} s; reward loss GOED "
           f"{metrics['loss_goed']:.3f}, TE {metrics['loss_te']:.3f}; held-out AUC "
           f"{metrics.get('heldout_auc', math.nan):.3f} (balanced {metrics.get('heldout_auc_balanced', math.nan):.3f}); learner success {metrics['success_goed']:.0%} (GOED) "
           f"{metrics['success_te']:.0%} (TE); val AUC by scene: {per_scene} -> {dest / 'reward.pt'}")
    outputs = {"reward": dest / "reward.pt", "curves": dest / "curves.csv", "metrics": dest / "metrics.json",
               "figure": fig, "config": dest / "config.yaml", "checkpoint": ckpt}
    return StageResult("irl", outputs, _finite(metrics), msg)


# --------------------------------------------------------------------------------------------- score
def _score_dt(cfg: Config, path: Path) -> float:
    if cfg.irl.score_dt is not None:
        if not cfg.irl.score_dt > 0:
            raise IdcError(f"irl.score_dt must be > 0, got {cfg.irl.score_dt}")
        return float(cfg.irl.score_dt)
    text = str(path).lower()
    hits = sorted((k for k in cfg.data.dt if k.lower() in text), key=len, reverse=True)
    if not hits:
        raise IdcError(f"{path}: cannot tell the sampling interval from the file name (known scenes: "
                       f"{', '.join(sorted(cfg.data.dt))}); pass irl.score_dt=<seconds per frame step>")
    return float(cfg.data.dt[hits[0]])


_ROWS = (("all pairs", "auc"), ("rotations", "auc/rotation"), ("speed changes", "auc/speed"),
         ("balanced", "auc/balanced"))


def comparison_table(title: str, cmp: dict):
    """A rich table of :func:`idc.algos.irl.eval.compare_aucs`: the reward, both heuristics and the margin
    over the better one, per perturbation, per kind and overall."""
    from rich.table import Table

    from idc.algos.irl.eval import HEURISTICS, PERTURBATIONS

    has_reward = "reward/auc" in cmp
    table = Table(title=title)
    table.add_column("paired AUC")
    for c in (("R_theta",) if has_reward else ()) + HEURISTICS + (("margin",) if has_reward else ()):
        table.add_column(c, justify="right")
    rows = [(m, f"auc/{m}") for m in PERTURBATIONS] + list(_ROWS)
    for label, key in rows:
        vals = [cmp[f"{n}/{key}"] for n in (("reward",) if has_reward else ()) + HEURISTICS]
        if has_reward:
            vals.append(cmp[f"margin/{key}"])
        table.add_row(label, *(f"{v:+.3f}" if has_reward and j == len(vals) - 1 else f"{v:.3f}"
                               for j, v in enumerate(vals)))
    return table


def val_comparison(net, val, dt) -> dict[str, float]:
    """:func:`idc.algos.irl.eval.compare_aucs` on each scene of the validation rows ``val`` and on all of
    them: flat keys ``val_<scene>_<scorer>_<auc key>`` (``/`` → ``_``; scene ``all`` pools the scenes)."""
    from idc.algos.irl import eval as irl_eval

    out: dict[str, float] = {}
    scenes = sorted(val["scene"].unique())
    for scene in [*scenes, "all"]:
        rows = val if scene == "all" else val[val["scene"] == scene]
        real, pert = irl_eval.next_step_pairs(rows, dt, memory=irl_eval.reward_layout(net).dim > 24)
        cmp = irl_eval.compare_aucs(net, real, pert)
        out.update({f"val_{scene}_{k.replace('/', '_')}": v for k, v in cmp.items()})
    return out


def read_tracks(path: Path, dt: float):
    """The tracks of an ETH/UCY file (:func:`idc.data.ethucy.read_trajectories`: the 4-column
    ``frame ped x y`` files and the 8-column ``obsmat.txt`` ones); a bad file is a one-line IdcError."""
    from idc.data.ethucy import read_trajectories

    try:
        return read_trajectories(path, dt)
    except (ValueError, OSError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise IdcError(msg if msg.startswith((str(path), path.name)) else f"{path}: {msg}") from None


def score(cfg: Config, path: str | Path) -> StageResult:
    """Score an ETH/UCY trajectory file with a saved reward: the paired AUC of :mod:`idc.algos.irl.eval`.

    Every pedestrian with at least two rows becomes a goal-oriented episode (goal = its last position), with
    the GOED builder (:func:`idc.data.goed.build_goed`, walkable box fitted to the file, ``goed.box_pad``).
    Each real next step is paired with its rotated and re-speeded perturbations; the reward and the two
    no-learning heuristics rank the same pairs. Prints the comparison (overall, per perturbation and kind,
    the margin over the better heuristic) and writes ``outputs/irl/<scene>/scores/<file stem>.json`` (the
    comparison) and ``<file stem>.csv`` (per pedestrian: steps, mean/min/max R_θ). Without
    ``irl.reward_path`` the reward is ``outputs/irl/<scene>/reward.pt``, or the shipped one under ``models/``;
    ``irl.reward_path=shipped`` (``--reward shipped``) takes the shipped one. A reward trained at
    ``profile=quick`` gets a one-line note that names the shipped reward.
    """
    from rich.console import Console
    from rich.markup import escape

    from idc import shipped
    from idc.algos.irl import eval as irl_eval
    from idc.data.goed import FEATURE_COLUMNS, build_goed, fit_walkable_box
    from idc.sim.scene import make_box_scene

    path = Path(path)
    if not path.is_file():
        raise IdcError(f"{path}: no such trajectory file")
    dt = _score_dt(cfg, path)
    tracks = read_tracks(path, dt)  # a bad file is reported before anything else
    shipped_path = Path(cfg.paths.models) / "irl" / cfg.scene.name / "reward.pt"
    if cfg.irl.reward_path == "shipped" and not Path("shipped").exists():  # --reward shipped
        if not shipped_path.is_file():
            raise IdcError(f"{shipped_path}: no shipped reward for scene {cfg.scene.name} (--reward shipped)")
        shipped.verify(Path(cfg.paths.models), shipped_path.relative_to(cfg.paths.models))
        reward_path = shipped_path
    elif cfg.irl.reward_path:
        reward_path = Path(cfg.irl.reward_path)
    else:
        reward_path = shipped.fallback(cfg, irl_dir(cfg) / "reward.pt", "reward")
    from idc.stages.social_reward import load_social_reward, quick_budget

    net, _ = load_social_reward(reward_path)
    if quick_budget(reward_path):  # the demo's plumbing-only reward: say so, and name the usable one
        hint = f"; the shipped reward is {shipped_path}: pass --reward shipped" if shipped_path.is_file() else ""
        Console(stderr=True, emoji=False, highlight=False, soft_wrap=True).print(
            f"note: {reward_path} was trained at profile=quick, a plumbing check of seconds, not a usable "
            f"walking reward{hint}", markup=False)
    box = fit_walkable_box(tracks, cfg.goed.box_pad)
    scene = make_box_scene(*box, name=path.stem)
    try:
        df = build_goed(tracks, path.stem, dt, scene.ray_distances, min_frames=2, min_displacement=0.0,
                        scene_code=0)
    except ValueError as exc:
        raise IdcError(f"{path}: {exc}") from None
    if df.empty:
        raise IdcError(f"{path}: no pedestrian with at least two rows to score")
    memory = irl_eval.reward_layout(net).dim > 24
    real, pert = irl_eval.next_step_pairs(df, dt, memory=memory)
    if real.shape[0] == 0:
        raise IdcError(f"{path}: no step with a successor and a speed of at least 0.2 m/s to pair")
    cmp = irl_eval.compare_aucs(net, real, pert)
    raw = df.sort_values(["episode", "step"], kind="stable")
    feats = raw[list(FEATURE_COLUMNS)].to_numpy(np.float64)
    if memory:  # each row's previous velocity: the row before's own velocity (the first row: its own)
        ep = raw["episode"].to_numpy()
        prev = np.r_[feats[:1, 22:24], feats[:-1, 22:24]]
        first = np.r_[True, ep[1:] != ep[:-1]]
        prev[first] = feats[first, 22:24]
        feats = np.concatenate([feats, prev], axis=1)
    r = irl_eval.score_raw(net, feats)
    per = (raw.assign(reward=r).groupby("ped")["reward"]
           .agg(steps="size", mean_reward="mean", min_reward="min", max_reward="max").reset_index())
    scores_dir = irl_dir(cfg) / "scores"
    out_csv, out_json = scores_dir / f"{path.stem}.csv", scores_dir / f"{path.stem}.json"
    io.write_csv(out_csv, per)
    io.write_json(out_json, {"file": str(path), "dt": dt, "reward": str(reward_path), "steps": len(df),
                             "pedestrians": len(per), **cmp})
    Console(stderr=True, emoji=False).print(comparison_table(escape(
        f"{path.name}: {real.shape[0]} real next steps x {pert.shape[1]} perturbations, dt {dt:.3f} s "
        f"(reward {reward_path})"), cmp))
    metrics = {"irl/score/pedestrians": float(len(per)), "irl/score/steps": float(len(df)),
               **{f"irl/score/{k}": float(v) for k, v in cmp.items()}}
    better = max(irl_eval.HEURISTICS, key=lambda h: cmp[f"{h}/auc"])
    msg = (f"idc irl score: {path.name}: paired AUC {cmp['reward/auc']:.3f} (rotations "
           f"{cmp['reward/auc/rotation']:.3f}, speed {cmp['reward/auc/speed']:.3f}); goal "
           f"{cmp['goal/auc']:.3f}, goal+walk {cmp['goal_walk/auc']:.3f}; margin over {better} "
           f"{cmp['margin/auc']:+.3f} -> {out_json}")
    return StageResult("irl-score", {"scores": out_csv, "comparison": out_json}, metrics, msg)
