"""Evaluation conditions, the axis next to scene and policy: how the crowd treats the robot.

* ``reactive`` — social-force pedestrians that see the robot and step aside (``crowd.robot_visible=true``);
  the crowd then depends on the robot's path, so only the initial crowd is shared between policies.
* ``blind`` — the same social-force pedestrians, but they ignore the robot (``robot_visible=false``): the
  crowd's whole future is fixed by the seed, the same for every policy and for the oracle.
* ``replay`` — recorded people (ETH/UCY tracks) in the walkable box fitted to their tracks, with the robot's
  own seeded start–goal pairs along and across the people's main flow (:mod:`idc.eval.fairness`).

Reactive and blind run in ``eval.scenes`` (plus the density cells ``eval.density``: scene
``eval.density_scene`` with the blind crowd at that many pedestrians); replay runs on ``eval.replay_scenes``
(ETH/UCY scene names of the fetched data) or on one file, ``eval.replay_file`` (``idc eval --replay FILE``).
Every episode of every cell is fair (:mod:`idc.eval.fairness`). A *cell* is one (condition, scene).

The crowd's settings: the social-force section is ``crowd`` when ``crowd=social_force`` is composed (so
``crowd=social_force crowd.sfm_v0=1.0`` changes both simulated conditions), else ``conf/crowd/social_force``;
``robot_visible`` belongs to the condition. An override that cannot take effect is a
:class:`~idc.errors.ConfigError` (:func:`check_overrides`).
"""

from __future__ import annotations

import dataclasses
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from idc.errors import ConfigError, IdcError
from idc.eval import fairness

CONDITIONS = ("reactive", "blind", "replay")
#: conditions whose crowd future does not depend on the robot (the oracle applies)
OPEN_LOOP = ("blind", "replay")
#: seconds per frame step of the 8-column ETH obsmat (2.5 Hz annotation, shared/data/eth_ucy_original)
OBSMAT_DT = 0.4


@dataclass
class Cell:
    """One (condition, scene) of the evaluation and its fair episodes."""

    condition: str
    scene: str  # the label in every table: eth, corridor, zara01, a file's stem, eth@25 (density)
    cfg: object  # the Config the cell's simulators are built from
    seeds: tuple = ()  # episode seeds (replay: the episode index, for pairing)
    counts: fairness.FairCounts = field(default_factory=fairness.FairCounts)
    tracks: object = None  # replay: the recording (DataFrame)
    sample_dt: float = 0.0
    box: tuple | None = None
    tasks: list | None = None  # replay: [(g0, start, goal, t_max, kind)] of the accepted episodes
    n_pedestrians: int | None = None

    @property
    def key(self) -> str:
        return f"{self.condition}/{self.scene}"

    def replay_data(self, episodes):
        """ReplayData of the given accepted episodes (in that order), or None for a simulated crowd."""
        if self.tasks is None:
            return None
        return fairness.replay_episodes(self.tracks, self.sample_dt, [self.tasks[k] for k in episodes],
                                        scene=self.scene)


# ------------------------------------------------------------------------------------------ simulators
def make_sim(cfg, batch_size: int, mode: str, replay_data=None, box=None):
    """A :class:`NavSim` of a cell: :func:`idc.params.make_sim`, or with a replay crowd of ``replay_data`` in
    the walkable ``box``."""
    from idc import params

    if replay_data is None:
        return params.make_sim(cfg, batch_size=batch_size, mode=mode, seed=cfg.seed)
    from idc.envs.nav_core import NavSim
    from idc.envs.replay import ReplayCrowd, ReplayParams
    from idc.sim.scene import make_box_scene

    scene = make_box_scene(*box, name=cfg.scene.name)
    rp = ReplayParams(radius=cfg.env.r_ped, dt=cfg.env.ped_dt, order="uniform", seed=cfg.seed)
    crowd = ReplayCrowd(scene, replay_data.n, batch_size, rp, data=replay_data)
    return NavSim(params.settings(cfg, batch_size, mode), scene, crowd, params.fmwr_params(cfg),
                  params.point_mass_params(cfg), seed=cfg.seed)


# ------------------------------------------------------------------------------------------ overrides
def _changed(a, b) -> list[str]:
    return [f.name for f in dataclasses.fields(a) if getattr(a, f.name) != getattr(b, f.name)]


def check_command_line(overrides, cfg) -> None:
    """Raise ConfigError for ``crowd.*`` overrides on the command line that idc eval would ignore: those of
    the composed random-walk crowd (even when they restate its defaults, as ``crowd.robot_visible=false``),
    and ``crowd.robot_visible``, which the condition decides."""
    keys = [o.split("=", 1)[0].lstrip("+~") for o in overrides or () if "=" in o]
    mine = [k for k in keys if k.startswith("crowd.")]
    if not mine:
        return
    if cfg.crowd.kind.value == "random_walk":
        raise ConfigError(f"{', '.join(mine)} cannot take effect: idc eval does not use the random-walk crowd (the "
                          f"composed one); its crowds are the conditions ({', '.join(CONDITIONS)}): e.g. "
                          f"--conditions blind, or crowd=social_force crowd.<key>=... for the simulated ones")
    if "crowd.robot_visible" in mine:
        raise ConfigError("crowd.robot_visible cannot take effect: in idc eval the condition decides it "
                          "(reactive: the pedestrians see the robot, blind: they do not); use --conditions")


@dataclasses.dataclass(frozen=True)
class Sections:
    """The config sections the cells are built from, composed at the stage boundary
    (:func:`idc.stages.sections.eval_sections`): ``crowds`` maps a crowd kind to its conf/crowd defaults
    (social_force, zara_replay and the composed crowd's kind), ``scenes`` a scene name to its section."""

    crowds: dict
    scenes: dict

    def scene(self, name: str):
        if name not in self.scenes:
            raise ConfigError(f"eval: scene '{name}' was not composed for this evaluation (known: "
                              f"{', '.join(sorted(self.scenes))})")
        return self.scenes[name]


def check_overrides(cfg, sections: Sections) -> None:
    """Raise ConfigError for a config the evaluation would silently ignore."""
    e = cfg.eval
    conds = list(e.conditions)
    bad = [c for c in conds if c not in CONDITIONS]
    if bad or not (conds or e.density):
        raise ConfigError(f"eval.conditions: unknown condition(s) {bad or '(none given)'}; choose from "
                          f"{', '.join(CONDITIONS)}")
    if len(set(conds)) != len(conds):
        raise ConfigError(f"eval.conditions lists a condition twice: {conds}")
    kind = cfg.crowd.kind.value
    default = sections.crowds[kind]
    changed = _changed(cfg.crowd, default)
    simulated = [c for c in conds if c != "replay"]
    if kind == "random_walk" and changed:
        keys = ", ".join(f"crowd.{k}={getattr(cfg.crowd, k)}" for k in changed)
        raise ConfigError(f"{keys} cannot take effect: idc eval does not use the random-walk crowd (the "
                          f"composed one); its crowds are the conditions ({', '.join(CONDITIONS)}): e.g. "
                          f"--conditions blind, or crowd=social_force crowd.<key>=... for the simulated ones")
    if kind == "social_force":
        if "robot_visible" in changed:
            raise ConfigError(f"crowd.robot_visible={cfg.crowd.robot_visible} cannot take effect: in idc eval "
                              f"the condition decides it (reactive: the pedestrians see the robot, blind: they "
                              f"do not); use --conditions {'blind' if not cfg.crowd.robot_visible else 'reactive'}")
        if not simulated:
            raise ConfigError(f"crowd=social_force cannot take effect with --conditions {','.join(conds)}: only "
                              f"the reactive and blind conditions simulate pedestrians")
    if kind == "zara_replay":
        if "replay" not in conds:
            raise ConfigError("crowd=zara_replay cannot take effect without the replay condition "
                              "(--conditions ...,replay)")
        for k in ("replay_split", "replay_order"):
            if k in changed:
                raise ConfigError(f"crowd.{k}={getattr(cfg.crowd, k)} cannot take effect: the evaluation's "
                                  f"replay episodes are its own fair start-goal pairs, not GOED targets")
    if (e.replay_file is not None or e.replay_dt is not None) and "replay" not in conds:
        raise ConfigError("eval.replay_file / eval.replay_dt (--replay, --replay-dt) cannot take effect without "
                          "the replay condition (--conditions ...,replay)")
    if e.replay_dt is not None and e.replay_file is None:
        raise ConfigError("eval.replay_dt (--replay-dt) needs a replay file (--replay FILE); the named scenes "
                          "use data.dt")
    if e.replay_dt is not None and not e.replay_dt > 0:
        raise ConfigError(f"eval.replay_dt must be > 0, got {e.replay_dt}")


# ------------------------------------------------------------------------------------------ cells
def _sf_crowd(cfg, visible: bool, sections: Sections):
    cr = cfg.crowd if cfg.crowd.kind.value == "social_force" else sections.crowds["social_force"]
    return dataclasses.replace(cr, robot_visible=visible)


def _replay_crowd(cfg, sections: Sections):
    return cfg.crowd if cfg.crowd.kind.value == "zara_replay" else sections.crowds["zara_replay"]


def _scene(cfg, name: str, sections: Sections):
    return cfg.scene if cfg.scene.name == name else sections.scene(name)


def clearance(cfg) -> float:
    """The fairness distance r_R + r_P + eval.fair_margin [m]."""
    return float(cfg.robot.radius + cfg.env.r_ped + cfg.eval.fair_margin)


def cell_config(cfg, condition: str, scene: str, sections: Sections, n_pedestrians: int | None = None):
    """The Config of a reactive or blind cell: scene ``scene`` (its own conf/scene file unless it is the
    composed one, whose overrides are kept), the social-force crowd seeing the robot or not, task eval.task."""
    from idc.config import TaskMode

    sc = _scene(cfg, scene, sections)
    if n_pedestrians is not None:
        sc = dataclasses.replace(sc, n_pedestrians=int(n_pedestrians))
    return dataclasses.replace(cfg, scene=sc, crowd=_sf_crowd(cfg, condition == "reactive", sections),
                               env=dataclasses.replace(cfg.env, task=TaskMode(cfg.eval.task)))


def simulated_cell(cfg, condition: str, scene: str, sections: Sections, n_pedestrians: int | None = None) -> Cell:
    """A reactive or blind cell with its fair seeds."""
    e = cfg.eval
    ccfg = cell_config(cfg, condition, scene, sections, n_pedestrians)
    label = scene if n_pedestrians is None else f"{scene}@{int(n_pedestrians)}"
    cell = Cell(condition, label, ccfg, n_pedestrians=ccfg.scene.n_pedestrians)
    seeds, counts = fairness.fair_seeds(lambda B: make_sim(ccfg, B, "adm"), e.seed, cell.key, e.repeats,
                                        clearance(cfg), e.fair_horizon, e.fair_attempts)
    cell.seeds, cell.counts = tuple(seeds), counts
    return cell


def replay_dt(path: Path, width8: bool) -> float | None:
    """Seconds per frame step of a known ETH/UCY file (by name), or None."""
    from idc.data.ethucy import DEFAULT_DT, SCENE_FILES

    for name, rel in SCENE_FILES.items():
        if Path(rel).name == path.name:
            return float(DEFAULT_DT[name])
    return OBSMAT_DT if width8 else None


def _read_file(path: str, dt: float | None):
    from idc.data.ethucy import read_trajectories

    p = Path(path)
    if not p.is_file():
        raise IdcError(f"replay file '{path}' not found")
    with p.open("rb") as fh:
        width8 = len(fh.readline().split()) == 8
    dt = dt if dt is not None else replay_dt(p, width8)
    if dt is None:
        raise ConfigError(f"replay file '{path}': unknown sampling interval; give it with --replay-dt SECONDS")
    return read_trajectories(p, dt), float(dt), p.stem


def replay_cell(cfg, sections: Sections, scene: str | None = None) -> Cell:
    """A replay cell of the scene ``scene`` (fetched data) or of ``eval.replay_file``, with its fair tasks."""
    from idc.config import SceneConfig
    from idc.data.goed import fit_walkable_box

    e = cfg.eval
    if scene is None:
        tracks, dt, label = _read_file(e.replay_file, e.replay_dt)
    else:
        from idc.data.tracks import load_tracks, raw_dir

        if scene not in cfg.data.dt:
            raise ConfigError(f"eval.replay_scenes: '{scene}' has no sampling interval in data.dt (known: "
                              f"{', '.join(sorted(cfg.data.dt))})")
        tracks, dt, label = load_tracks(raw_dir(cfg.paths.data), scene, cfg.data.dt), float(cfg.data.dt[scene]), scene
    box = fit_walkable_box(tracks, cfg.goed.box_pad)
    poly = [[box[0], box[1]], [box[2], box[1]], [box[2], box[3]], [box[0], box[3]]]
    sc = SceneConfig(name=label, polygon=poly, waypoints=[], start=[box[0], box[1]], goal=[box[2], box[3]],
                     n_pedestrians=0, t_max=0.0, data_scene=scene)
    ccfg = dataclasses.replace(cfg, scene=sc, crowd=_replay_crowd(cfg, sections))
    cell = Cell("replay", label, ccfg, tracks=tracks, sample_dt=dt, box=box)
    step = int(tracks.attrs["frame_step"])
    g = (tracks["frame"].to_numpy() - int(tracks["frame"].min())) // step
    rng = np.random.default_rng([int(e.seed) & 0xFFFFFFFF, zlib.crc32(cell.key.encode())])
    axis = fairness.flow_axis(tracks)
    accepted: list = []
    counts = fairness.FairCounts()
    slack = float(ccfg.crowd.replay_time_slack)
    budget = e.repeats * e.fair_attempts
    while len(accepted) < e.repeats and counts.candidates < budget:
        need = e.repeats - len(accepted)
        cands = fairness.replay_candidates(rng, max(2 * need, 8), box, axis, (int(g.min()), int(g.max())), dt,
                                           cfg.robot.radius + e.fair_margin + 0.1, e.replay_min_length,
                                           e.replay_speed, slack)
        if not cands:
            break
        data = fairness.replay_episodes(tracks, dt, cands, scene=label)
        # the scene's time-out is a positive bound here; each episode's own comes with its replay data
        probe = dataclasses.replace(ccfg, scene=dataclasses.replace(sc, t_max=max(c[3] for c in cands)))
        sim = make_sim(probe, len(cands), "adm", data, box)
        ids = np.arange(len(cands))
        pos, act = fairness.crowd_future(sim, ids, [0] * len(cands), e.fair_horizon, queue=ids)
        codes = fairness.blocked(pos, act, data.start, data.goal, clearance(cfg))
        # candidates are examined in order until enough are fair: only those count
        fair_idx = np.flatnonzero(codes == 0)
        used = len(codes) if fair_idx.size < need else int(fair_idx[need - 1]) + 1
        take = [cands[i] for i in fair_idx[:need]]
        counts.add(codes[:used], len(take))
        accepted += take
    if len(accepted) < e.repeats:
        where = e.replay_file if scene is None else f"replay scene '{scene}'"
        raise fairness.UnfairError(
            f"{where}: cannot make {e.repeats} fair episodes ({len(accepted)} of {counts.candidates} candidate "
            f"start-goal pairs of >= {e.replay_min_length:g} m in its {box[2] - box[0]:.3g} x "
            f"{box[3] - box[1]:.3g} m box had nobody within {clearance(cfg):.2f} m of the start and goal for "
            f"{e.fair_horizon:g} s)")
    cell.tasks, cell.counts = accepted, counts
    cell.seeds = tuple(range(e.repeats))
    cell.cfg = dataclasses.replace(ccfg, scene=dataclasses.replace(sc, t_max=max(t[3] for t in accepted)))
    return cell


def plan_cells(cfg, sections: Sections) -> list[Cell]:
    """Every cell of the evaluation, in table order: conditions (config order) × scenes, then density
    (``sections``: :func:`idc.stages.sections.eval_sections`)."""
    e = cfg.eval
    cells = []
    for cond in e.conditions:
        if cond == "replay":
            scenes = [None] if e.replay_file is not None else list(e.replay_scenes)
            if not scenes:
                raise ConfigError("the replay condition needs eval.replay_scenes or --replay FILE")
            cells += [replay_cell(cfg, sections, s) for s in scenes]
        else:
            cells += [simulated_cell(cfg, cond, s, sections) for s in e.scenes]
    for n in e.density:
        if int(n) < 1:
            raise ConfigError(f"eval.density: pedestrian counts must be >= 1, got {n}")
        cells.append(simulated_cell(cfg, "blind", e.density_scene, sections, int(n)))
    keys = [c.key for c in cells]
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise ConfigError(f"evaluation cells named twice: {dup}")
    return cells
