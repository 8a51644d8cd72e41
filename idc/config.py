"""The one place that composes Hydra configs and turns them into typed dataclasses.

``load_config(["scene=corridor", "reward.force=false"])`` composes ``conf/config.yaml`` with the Hydra
compose API (no ``@hydra.main``, no change of working directory), validates the result against the
:class:`Config` schema below (unknown keys and wrong types are errors), resolves interpolations and returns a
:class:`Config` instance. Stages receive that object and nothing reads a ``DictConfig`` later.

Every way an override can be wrong becomes a :class:`~idc.errors.ConfigError` with a one-line message that
names the key and, for config groups, the valid choices; the CLI prints it and exits with code 2. That includes
values: every numeric field declares its rule beside it, ``lr: float = num(POS, 1e-4)`` (finite, sign, range, a
whole number for a count; :mod:`idc.config_rules`), collected in :data:`RULES` and checked by
:func:`validate_values` at conversion, with the rules between keys (:func:`validate_cross`), before any stage
starts.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional

from idc.config_rules import (  # noqa: F401 - the rules and their kinds are part of this module's API
    COORD,
    COUNT,
    COUNT0,
    CROSS_RULES,
    FRACTION,
    LOG_STD,
    NONNEG,
    POS,
    REAL,
    SEED,
    SEED_MAX,
    Rule,
    check_values,
    declared_rules,
    num,
    validate_cross,
)
from idc.errors import ConfigError

CONF_DIR = Path(__file__).resolve().parent.parent / "conf"


class YawMode(str, enum.Enum):
    """How the torque policy is kept from spinning the robot (MODEL.md §7.5, A8)."""

    project = "project"  # project increments onto the yaw-free subspace (default)
    penalty = "penalty"  # literal per-wheel saturation plus the R_psi and R_sq penalty terms
    observe = "observe"  # literal saturation; the state gains (cos phi, sin phi, omega): 33-D
    none = "none"  # the paper's literal setting


class CrowdKind(str, enum.Enum):
    random_walk = "random_walk"
    social_force = "social_force"
    zara_replay = "zara_replay"


class AlgoName(str, enum.Enum):
    a2c = "a2c"
    ppo = "ppo"


class RobotKind(str, enum.Enum):
    fmwr = "fmwr"
    point_mass = "point_mass"


class Controller(str, enum.Enum):
    goal_pd = "goal_pd"
    random = "random"
    zero = "zero"


class ForceVariant(str, enum.Enum):
    goal = "goal"
    velocity_error = "velocity_error"


class TaskMode(str, enum.Enum):
    random = "random"
    fixed = "fixed"


class Guidance(str, enum.Enum):
    """What the goal vector of the robot's state (and of R_f and σ) points at (docs/DEVIATIONS.md)."""

    goal = "goal"  # the goal itself (MODEL.md §5)
    route = "route"  # the scene's next route waypoint while the straight path is blocked, then the goal


@dataclass
class PathsConfig:
    root: str = "."
    data: str = "${paths.root}/data"
    outputs: str = "${paths.root}/outputs"
    models: str = "${paths.root}/models"  # the shipped trained models (idc/shipped.py), used when outputs/ lacks them


@dataclass
class SimConfig:
    controller: Controller = Controller.goal_pd
    episodes: int = num(COUNT, 2)
    batch_size: int = num(COUNT, 2)
    kp: float = num(NONNEG, 2.0)
    kv: float = num(NONNEG, 2.0)
    v_pref: float = num(POS, 1.2)


@dataclass
class SceneConfig:
    name: str = "eth"
    kind: str = "polygon"
    polygon: List[List[float]] = num(COORD, factory=list)
    waypoints: List[List[float]] = num(COORD, factory=list)
    start: List[float] = num(COORD, factory=lambda: [0.0, 0.0])
    goal: List[float] = num(COORD, factory=lambda: [0.0, 0.0])
    n_pedestrians: int = num(COUNT0, 15)
    t_max: float = num(POS, 90.0)
    data_scene: Optional[str] = None  # replay scenes: the ETH/UCY scene whose tracks are replayed


@dataclass
class CrowdConfig:
    kind: CrowdKind = CrowdKind.random_walk
    dv: float = num(NONNEG, 0.05)
    v_max: float = num(POS, 1.8)
    v_init: float = num(NONNEG, 1.2)
    v_init_min: float = num(NONNEG, 0.5)
    v_init_max: float = num(NONNEG, 1.7)
    robot_clearance: float = num(NONNEG, 1.5)
    ped_clearance: float = num(NONNEG, 0.6)
    robot_visible: bool = False
    respawn_avoid_robot: bool = False  # respawns keep robot_clearance from the robot's current position
    sfm_v0: float = num(NONNEG, 1.3)
    sfm_v0_random: bool = False
    sfm_lambda: float = num(FRACTION, 0.5)
    replay_split: str = "all"  # zara_replay: target pedestrians of the GOED split: all | train | val
    replay_order: str = "uniform"  # zara_replay: episode choice at reset: uniform | cycle
    replay_time_slack: float = num(NONNEG, 4.0)  # zara_replay: time-out T_j + slack [s] (MODEL.md §8.7)


@dataclass
class RobotConfig:
    kind: RobotKind = RobotKind.fmwr
    m_b: float = num(POS, 30.0)
    m_w: float = num(POS, 1.0)
    r: float = num(POS, 0.075)
    a: float = num(POS, 0.20)
    b: float = num(POS, 0.20)
    I_w: float = num(POS, 4.0e-3)
    I_b: float = num(POS, 1.3)
    b_v: float = num(NONNEG, 0.01)
    tau_c: float = num(NONNEG, 0.20)
    eps: float = num(POS, 0.1)
    dtau_max: float = num(POS, 1.0)
    tau_max: float = num(POS, 2.0)
    radius: float = num(NONNEG, 0.36)
    v_max: float = num(POS, 1.5)


@dataclass
class EnvConfig:
    batch_size: int = num(COUNT, 8)
    control_dt: float = num(POS, 0.02)
    decision_steps: int = num(COUNT, 1)
    increment_scale: Optional[float] = num(POS, None)  # FMWR torque increment per decision = increment_scale x dtau_max x a
    adm_decision_dt: float = num(POS, 0.4)
    ped_dt: float = num(POS, 0.05)
    rk4_substeps: int = num(COUNT, 4)
    yaw_mode: YawMode = YawMode.project
    guidance: Guidance = Guidance.goal
    train_scenes: Optional[List[str]] = None  # idc rl train: scenes trained at once (envs split evenly); null = scene
    goal_eps: float = num(POS, 0.3)
    r_ped: float = num(NONNEG, 0.25)
    task: TaskMode = TaskMode.random
    min_task_distance: float = num(NONNEG, 8.0)
    t_max: Optional[float] = num(POS, None)


@dataclass
class RewardConfig:
    force: bool = True
    force_variant: ForceVariant = ForceVariant.goal
    social: bool = True
    social_path: Optional[str] = None
    c_s: float = num(NONNEG, 1.0)
    c_f: float = num(NONNEG, 0.05)
    c_o: float = num(NONNEG, 0.01)
    c_psi: float = num(NONNEG, 0.01)
    c_sq: float = num(NONNEG, 0.005)
    c_coll: float = num(NONNEG, 10.0)
    c_com: float = num(NONNEG, 10.0)
    c_disc: float = num(NONNEG, 0.0)
    c_acc: float = num(NONNEG, 0.0)
    c_time: float = num(NONNEG, 0.0)
    a_comfort: float = num(POS, 0.3)
    F_eps: float = num(POS, 1.0)
    v_pref: float = num(POS, 1.3)
    d_act: float = num(POS, 3.0)


@dataclass
class RlConfig:
    """Run-level keys of ``idc rl train`` (idc/stages/rl.py); budgets live in conf/profile/*.yaml."""

    resume: bool = False  # continue the run in outputs/rl/<run name>/ from its checkpoint.pt
    run_name: Optional[str] = None  # null: derived from the config (idc/stages/rl.py: run_name)
    tag: Optional[str] = None  # appended to the derived run name (labelled deviations, e.g. "fast")
    target_completion: Optional[float] = num(FRACTION, None)  # also stop once the eval completion rate reaches this
    patience: Optional[int] = num(COUNT, None)  # also stop after this many evaluations without a better best iterate
    constant_social: Optional[float] = num(Rule(lo=-1, hi=0), None)  # stand-in R_theta (in [-1, 0]) while no IRL reward is trained
    bc_frames: int = num(COUNT0, 0)  # > 0: warm start by imitation of rl.bc_teacher on this many decisions per round
    bc_epochs: int = num(COUNT, 20)
    bc_rounds: int = num(COUNT, 1)  # DAgger rounds of bc_frames each: 1 = plain behaviour cloning of the teacher
    bc_teacher: Optional[str] = None  # warm start by imitating: null (none) | goal_pd | social_force (sf_robot.py)
    bc_teacher_params: Dict[str, float] = num(REAL, factory=dict)  # social_force teacher: SFRobotParams overrides
    bc_launch_time: float = num(NONNEG, 0.0)  # DAgger: states in the first bc_launch_time s of an episode (the launch from rest)
    bc_launch_weight: float = num(POS, 1.0)  # weigh this many times as much in the imitation loss (1 or time 0: unweighted)
    critic_warmup: int = num(COUNT0, 0)  # first iterations update only the critic (after a warm start)
    keep_best: bool = False  # policy.pt = the evaluated iterate with the best eval completion (then TAR); last.pt = last
    init_policy: Optional[str] = None  # warm start (curriculum): actor+critic weights from this policy.pt
    collector: str = "single"  # single (torchrl Collector) | multisync (MultiSyncCollector, 2 workers)
    eval_task: Optional[str] = None  # task of the TAR evaluation episodes: null = env.task | fixed | random
    eval_seed: int = num(SEED, 4242)  # base seed of the TAR evaluation episodes (the same episodes every iteration)


@dataclass
class AlgoConfig:
    name: AlgoName = AlgoName.a2c
    lr: float = num(POS, 1.0e-4)
    weight_decay: float = num(NONNEG, 1.0e-4)
    gamma: float = num(FRACTION, 0.99)
    lmbda: float = num(FRACTION, 1.0)
    frames_per_batch: int = num(COUNT, 3000)
    num_envs: int = num(COUNT, 6)
    minibatches: int = num(COUNT, 1)
    epochs: int = num(COUNT, 1)
    entropy_coef: float = num(NONNEG, 0.0)
    clip_epsilon: float = num(POS, 0.2)
    grad_clip: float = num(POS, 0.5)
    normalize_advantage: bool = False
    max_iterations: int = num(COUNT0, 2000)
    convergence_window: int = num(COUNT, 10)
    convergence_threshold: float = num(NONNEG, 1.0)
    eval_episodes: int = num(COUNT, 5)
    eval_every: int = num(COUNT, 1)  # TAR evaluation every N iterations (the paper: every iteration)
    stop_at_convergence: bool = True  # stop at the §9 loss criterion (else run to max_iterations)
    hidden: List[int] = num(COUNT, factory=lambda: [128, 128, 128])
    init_log_std: float = num(LOG_STD, -1.2039728043259361)
    init_head_gain: Optional[float] = num(POS, None)  # actor output layer: orthogonal init x this gain, zero bias (None: torch default)
    checkpoint_every: int = num(COUNT, 10)


@dataclass
class IrlConfig:
    rounds: int = num(COUNT, 480)
    lr: float = num(POS, 3.0e-4)
    lr_schedule: str = "cosine"  # reward-net lr over the rounds: cosine (to 0 at irl.rounds) | constant
    weight_decay: float = num(NONNEG, 1.0e-3)
    hidden: List[int] = num(COUNT, factory=lambda: [128, 128, 128])
    reward_steps: int = num(COUNT, 3)  # reward Adam steps per round
    batch: int = num(COUNT, 256)
    rl_iterations: int = num(COUNT, 5)  # A2C updates per IRL round (MODEL.md §8.7 step 1)
    rl_steps: int = num(COUNT, 50)  # decisions per env per A2C update
    goed_envs: int = num(COUNT, 21)  # E_G envs per GOED scene: 2 x 21 x 50 = 2100 decisions (70 %)
    te_envs: int = num(COUNT, 18)  # TE envs: 18 x 50 = 900 decisions (30 %)
    sample_goed: int = num(COUNT, 16)  # sampled E_G episodes per GOED scene (2 x 16 = 32 start states)
    sample_te: int = num(COUNT, 8)
    te_t_max: float = num(POS, 40.0)  # s, TE episode time-out for the IRL learner
    collision_penalty: float = num(NONNEG, 10.0)
    learner_radius: float = num(NONNEG, 0.0)  # m, the point-mass learner's body radius (contact at radius + r_ped)
    goed_contact: bool = True  # pedestrian contact (collision) of the learner in GOED-replay (walls always)
    sample_max_steps: int = num(COUNT, 150)  # cap on a sampled episode's length (decisions)
    rl_lr: float = num(POS, 3.0e-4)
    rl_weight_decay: float = num(NONNEG, 1.0e-4)
    rl_gamma: float = num(FRACTION, 0.9)
    rl_lmbda: float = num(FRACTION, 0.95)
    entropy_coef: float = num(NONNEG, 1.0e-3)
    rl_minibatches: int = num(COUNT, 6)
    rl_grad_clip: float = num(POS, 0.5)
    policy_hidden: List[int] = num(COUNT, factory=lambda: [128, 128, 128])
    init_log_std: float = num(LOG_STD, -1.2039728043259361)
    rl_algo: str = "ppo"  # IRL learner loss: ppo (torchrl ClipPPOLoss) | a2c (torchrl A2CLoss)
    rl_epochs: int = num(COUNT, 4)  # passes over each collected batch (ppo; a2c uses 1)
    rl_clip_epsilon: float = num(POS, 0.2)  # ppo clip range
    monitor_estimator: str = "unbiased"  # reward-loss L_sq estimator: unbiased | plugin (MODEL.md §8.5)
    checkpoint_every: int = num(COUNT, 10)
    resume: bool = False
    auc_max_rows: int = num(COUNT0, 0)  # held-out AUC: 0 = every validation step
    reward_init_bias: float = num(REAL, 1.0)  # initial bias of g_theta's output: R_theta starts near -0.12 everywhere
    torch_threads: int = num(COUNT0, 1)  # intra-op threads during training (small MLPs; 0 = leave torch's default)
    workers: int = num(Rule(lo=0, hi=1, integer=True), 1)  # 1: the TE's envs (and one GOED sampling env) step in a second process; 0: all in one
    bc_rounds: int = num(COUNT0, 4)  # DAgger warm start of the learner before round 1 (idc.algos.irl.bc); 0 = off
    bc_frames: int = num(COUNT0, 6000)  # decisions per DAgger round (GOED-replay envs, train split)
    bc_epochs: int = num(COUNT0, 30)  # passes over the DAgger labels after each DAgger round
    bc_lr: float = num(POS, 1.0e-3)  # Adam lr of the warm start
    bc_log_std: Optional[float] = num(LOG_STD, -2.302585092994046)  # actor log sigma after the warm start (None: keep irl.init_log_std)
    bc_hold_rounds: int = num(COUNT0, 0)  # rounds 1..bc_hold_rounds after the warm start train the critic only
    reward_path: Optional[str] = None  # idc irl score: reward file (default outputs/irl/<scene>/reward.pt)
    score_dt: Optional[float] = num(POS, None)  # idc irl score: sampling interval [s] (default: from data.dt by name)
    estimator: str = "conditional"  # reward update: conditional (one-step GCL) | maxent (§8.4) | logistic
    env_every: int = num(COUNT, 20)  # conditional: rounds between env phases (forward RL, sampling, monitor)
    cond_samples: int = num(COUNT, 32)  # conditional: sampling-policy draws per expert transition
    sampler_min_std: float = num(POS, 0.3)  # conditional: sampling policy std bounds [m/s]
    sampler_max_std: float = num(POS, 1.0)
    sampler_init_std: float = num(POS, 1.0)
    sampler_lr: float = num(POS, 1.0e-3)
    sampler_broad: float = num(FRACTION, 0.0)  # conditional: fraction of the draws from the initial (broad) sampling policy
    replay: int = num(COUNT0, 1)  # rounds of learner states pooled into B_pi: 1 = this round's only (§8.7), 0 = every round so far
    replay_states: int = num(COUNT0, 0)  # learner states kept per round in the replay (0 = all of them)
    memory: bool = True  # the reward reads the own velocity one step earlier (social-26-mem-v2); false: social-24-v1
    anchor: float = num(NONNEG, 1.0)  # conditional: weight of the penalty pinning the mean expert logit at irl.reward_init_bias


@dataclass
class EvalConfig:
    """``idc eval`` (MODEL.md §11.1): paired seeded episodes of every policy in every scene."""

    repeats: int = num(COUNT, 100)
    scenes: List[str] = field(default_factory=lambda: ["eth", "corridor"])
    seed: int = num(SEED, 1000)
    policies: List[str] = field(
        default_factory=lambda: ["idc_sran", "idc", "adm_rl", "goal_pd", "social_force", "orca", "orca_pm"])
    policy_paths: Dict[str, str] = field(default_factory=dict)  # learned policy name -> policy.pt
    conditions: List[str] = field(default_factory=lambda: ["reactive"])  # reactive | blind | replay
    replay_scenes: List[str] = field(default_factory=lambda: ["zara01", "zara02"])  # replay: ETH/UCY scenes
    replay_file: Optional[str] = None  # replay: one ETH/UCY file (4 or 8 columns) instead of replay_scenes
    replay_dt: Optional[float] = num(POS, None)  # seconds per frame step of replay_file (null: known files by name)
    replay_min_length: float = num(POS, 6.0)  # replay: shortest robot start-goal distance [m]
    replay_speed: float = num(POS, 0.6)  # replay: time-out = distance / replay_speed + crowd.replay_time_slack
    fair_margin: float = num(NONNEG, 0.2)  # fair episodes: nobody within r_R + r_P + fair_margin of start or goal ...
    fair_horizon: float = num(NONNEG, 1.0)  # ... at t = 0 and for this many seconds of crowd motion
    fair_attempts: int = num(COUNT, 50)  # candidate crowds / tasks per episode before giving up
    density: List[int] = num(COUNT, factory=list)  # density stress test: blind crowd of these sizes
    density_scene: str = "eth"
    oracle: bool = True  # space-time oracle in the blind and replay cells (idc/controllers/oracle.py)
    oracle_params: Dict[str, float] = num(REAL, factory=dict)  # idc/controllers/oracle.py OracleParams
    orca: Dict[str, float] = num(REAL, factory=dict)  # ORCA baseline parameters (idc/controllers/orca.py)
    task: TaskMode = TaskMode.fixed  # fixed: the scene's start and goal (MODEL.md §10.3) | random
    workers: int = num(COUNT0, 0)  # worker processes; 0 = all available cores
    batch_size: int = num(COUNT, 25)  # episodes stepped together in one simulator (one work unit)
    timing_period: float = num(NONNEG, 0.2)  # time one single-robot decision per this many simulated seconds; 0 = off
    timing_episodes: int = num(COUNT0, 10)  # ... in the first this many episodes of each (condition, scene, policy)
    dt_log: float = num(POS, 0.4)  # common acceleration sampling period [s] (A38)
    n_boot: int = num(COUNT, 2000)  # bootstrap resamples for the CIs of means
    figures: bool = True
    figure_episode: int = num(COUNT0, 0)  # the episode shown in the per-episode figures and the GIF
    closeups: int = num(COUNT0, 4)  # episodes shown in the interaction close-ups (Fig. 16)
    gif: bool = True
    gif_dt: float = num(POS, 0.2)  # simulated seconds per GIF frame
    gif_fps: int = num(COUNT, 10)
    sf_robot: Dict[str, float] = num(REAL, factory=dict)  # SFRobotParams overrides (idc/controllers/sf_robot.py)


@dataclass
class GoedConfig:
    scenes: List[str] = field(default_factory=lambda: ["zara01", "zara02"])
    min_frames: int = num(Rule(lo=2, integer=True), 8)
    min_displacement: float = num(NONNEG, 2.0)
    box_pad: float = num(NONNEG, 0.2)
    val_fraction: float = num(Rule(lo=0, hi=1, hi_open=True), 0.2)
    seed: int = num(SEED, 0)


@dataclass
class DataConfig:
    source: str = "../shared/data/eth_ucy"
    dt: Dict[str, float] = num(POS, factory=dict)


@dataclass
class TrackingConfig:
    enabled: bool = True
    experiment: str = "idc"
    uri: Optional[str] = None


@dataclass
class RayLauncherConfig:
    """``launcher=ray`` (idc/launch/ray_backend.py, docs/RAY.md)."""

    address: Optional[str] = None  # null: start a local Ray cluster here; else "<head>:6379" or "auto"
    num_cpus: Optional[int] = num(COUNT, None)  # local cluster only: CPUs it offers (null: all available cores)
    cpus_per_task: float = num(POS, 1.0)  # CPUs Ray reserves per work unit (eval chunk or training seed)
    log_to_driver: bool = False  # forward the workers' stdout/stderr to this terminal


@dataclass
class LauncherConfig:
    """Where parallel work runs: ``local`` (this machine's processes) or ``ray`` (a Ray cluster)."""

    name: str = "local"  # local | ray (conf/launcher/*.yaml)
    ray: RayLauncherConfig = field(default_factory=RayLauncherConfig)


@dataclass
class SweepArm:
    """One arm of an ablation sweep: a name and the overrides composed on top of the command's own."""

    name: str = ""  # a word: the run names and eval policy names carry it
    overrides: List[str] = field(default_factory=list)


@dataclass
class SweepConfig:
    """``idc rl sweep`` (idc/stages/sweep.py): one training run per (arm, seed), run names ``<name>-s<seed>``
    (no arms) or ``<name>-<arm>-s<seed>``; rliable aggregates over the seeds of each arm."""

    seeds: List[int] = num(SEED, factory=lambda: [0, 1, 2, 3])
    name: Optional[str] = None  # null: the run name of the config (idc/stages/rl.py: run_name)
    arms: Optional[List[SweepArm]] = None  # null: one arm, the composed config
    bootstrap_reps: int = num(COUNT, 2000)  # stratified bootstrap resamples of the 95% CIs (rliable)
    bootstrap_seed: int = num(SEED, 0)  # seed of those resamples (the numbers are the same run to run)
    eval: bool = False  # after training: one paired `idc eval` of every (arm, seed) policy, paired.md


@dataclass
class Config:
    seed: int = num(SEED, 0)
    profile_name: str = "default"
    paths: PathsConfig = field(default_factory=PathsConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    crowd: CrowdConfig = field(default_factory=CrowdConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    algo: AlgoConfig = field(default_factory=AlgoConfig)
    irl: IrlConfig = field(default_factory=IrlConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    goed: GoedConfig = field(default_factory=GoedConfig)
    data: DataConfig = field(default_factory=DataConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    rl: RlConfig = field(default_factory=RlConfig)
    launcher: LauncherConfig = field(default_factory=LauncherConfig)
    sweep: SweepConfig = field(default_factory=SweepConfig)

#: The rule of every numeric leaf of :class:`Config`, by dotted key, collected from the fields' declarations
#: (:func:`num`); ``tests/faults/test_values.py`` checks that every int/float leaf, ``Optional`` or inside a list
#: or dict, has one. :func:`validate_values` applies them when a config is converted, so a bad value is one line
#: naming the key before any stage starts; tools/gen_config_reference.py prints them in docs/CONFIG.md.
RULES: dict[str, Rule] = declared_rules(Config)


def numeric_leaves(schema=None, prefix: str = "") -> dict[str, type]:
    """The dotted keys of every int/float leaf of a config dataclass (``Optional``, ``List`` and ``Dict`` of
    numbers included), with their number type."""
    import typing

    schema = schema or Config
    out: dict[str, type] = {}
    hints = typing.get_type_hints(schema)
    for f in dataclasses.fields(schema):
        key, tp = f"{prefix}{f.name}", hints[f.name]
        if dataclasses.is_dataclass(tp):
            out.update(numeric_leaves(tp, key + "."))
            continue
        while True:  # unwrap Optional[...], List[...], Dict[str, ...]
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            if typing.get_origin(tp) in (typing.Union, list, dict) and args:
                tp = args[-1]
            else:
                break
        if tp in (int, float):
            out[key] = tp
    return out


def validate_values(cfg: Config) -> None:
    """Check every numeric leaf of ``cfg`` against its declared rule (:data:`RULES`); the first bad value is a
    one-line :class:`ConfigError` naming the key, the allowed range and the value."""
    check_values(cfg, RULES)


def group_choices(group: str) -> list[str]:
    """The options of a config group: the YAML files in ``conf/<group>/``."""
    return sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))


def config_groups() -> list[str]:
    return sorted(p.name for p in CONF_DIR.iterdir() if p.is_dir())


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _check_group_choices(overrides: list[str]) -> None:
    """Name the valid choices for a bad ``group=choice`` before Hydra reports it less plainly."""
    groups = set(config_groups())
    for ov in overrides:
        m = re.fullmatch(r"([+~]?)([\w.]+)=(.*)", ov)
        if not m:
            continue
        key, value = m.group(2), m.group(3)
        if key in groups:
            choices = group_choices(key)
            if value not in choices:
                raise ConfigError(
                    f"unknown choice '{value}' for config group '{key}' (valid: {', '.join(choices)})"
                )


def _unknown_key_message(key: str) -> str:
    import difflib

    known = list(flatten(to_dict(Config())))
    close = difflib.get_close_matches(key, known, n=3, cutoff=0.6)
    hint = f" (did you mean {', '.join(close)}?)" if close else ""
    return f"unknown config key '{key}'{hint}"


#: Hydra compositions of this process, by their group choices and the conf files' stamp (:func:`compose`)
_COMPOSED: dict[tuple, Any] = {}


def _split_overrides(overrides: list[str]):
    """Hydra's own split of the overrides (hydra/_internal/defaults_list.py, ``Overrides``): the choices of
    config groups, which select the files composed, and the config overrides, which set values in the
    composition afterwards (as parsed :class:`hydra.core.override_parser.types.Override`). None for what is
    left to a plain compose: a parse error (Hydra words it), a sweep, a package (``@``), a nested group or a
    ``hydra.`` key."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except Exception:  # noqa: BLE001 - the plain compose raises Hydra's own error for it
        return None
    groups = set(config_groups())
    choices, values = [], []
    for text, ov in zip(overrides, parsed):
        key = ov.key_or_group
        if ov.is_sweep_override() or ov.package is not None or "/" in key or key.split(".")[0] == "hydra":
            return None
        if key in groups and not isinstance(ov.value(), dict):
            choices.append(text)
        else:
            values.append(ov)
    return choices, values


def compose(overrides: list[str] | None = None):
    """Compose the raw Hydra config (a DictConfig). Errors become :class:`ConfigError`.

    Hydra composes in two phases: the defaults list (the group choices) selects and merges the files, then
    the config overrides set values in the result (``ConfigLoaderImpl._apply_overrides_to_config``, in struct
    mode). The first phase costs ~0.4 s and depends only on the group choices, so its result is kept per
    process (by the choices and the conf files' modification times) and the second phase, Hydra's own
    function, runs on a copy: the same DictConfig as one ``hydra.compose`` of all the overrides."""
    import copy

    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra._internal.config_loader_impl import ConfigLoaderImpl
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    overrides = list(overrides or [])
    for ov in overrides:
        if "=" not in ov and not ov.startswith("~"):  # ~key deletes a key or a group's choice
            raise ConfigError(f"override '{ov}' is not of the form key=value")
    _check_group_choices(overrides)
    try:
        split = _split_overrides(overrides)
        if split is None:
            with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
                return hydra_compose(config_name="config", overrides=overrides)
        choices, values = split
        key = (tuple(choices), _conf_stamp())
        if key not in _COMPOSED:
            with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
                _COMPOSED[key] = hydra_compose(config_name="config", overrides=choices)
        cfg = copy.deepcopy(_COMPOSED[key])
        ConfigLoaderImpl._apply_overrides_to_config(values, cfg)
        return cfg
    except (HydraException, OmegaConfBaseException) as exc:
        msg = _one_line(exc)
        m = re.search(r"Could not override '([^']+)'", msg)
        if m:
            key = m.group(1)
            if "To append to your config" in msg or "not in struct" in msg:
                raise ConfigError(_unknown_key_message(key)) from None
            raise ConfigError(f"cannot override '{key}': {msg}") from None
        raise ConfigError(f"bad override: {msg}") from None


def compose_section(group: str, choice: str, schema):
    """The typed section ``schema`` built from ``conf/<group>/<choice>.yaml`` alone (e.g. another scene than
    the composed one), its numbers checked against their declared rules. Errors become :class:`ConfigError`
    naming the file."""
    from types import SimpleNamespace

    from omegaconf import OmegaConf

    raw = compose([f"{group}={choice}"])[group]
    try:
        section = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(schema), raw))
    except Exception as exc:  # noqa: BLE001 - OmegaConf raises many kinds
        raise ConfigError(f"conf/{group}/{choice}.yaml: {_one_line(exc)}") from None
    try:
        check_values(SimpleNamespace(**{group: section}), declared_rules(schema, f"{group}."))
    except ConfigError as exc:
        raise ConfigError(f"conf/{group}/{choice}.yaml: {exc}") from None
    return section


#: load_config results of this process, by (overrides, the environment variables the config reads, the
#: config files' names and modification times): a compose costs ~0.6 s, and a stage or test builds the same
#: config many times (one per GOED scene, per policy, ...). Each caller gets its own deep copy, so a caller
#: that edits its Config changes no other's; editing a file under conf/ (in a notebook, say) is seen at once.
_LOADED: dict[tuple, Config] = {}
_ENV_READ = ("IDC_DATA_SOURCE",)  # every ${oc.env:...} of conf/


def _conf_stamp() -> tuple:
    return tuple(sorted((str(p), p.stat().st_mtime_ns) for p in CONF_DIR.rglob("*.yaml")))


def load_config(overrides: list[str] | None = None) -> Config:
    """Compose, validate and convert the config to a :class:`Config` (interpolations resolved)."""
    import copy
    import os

    key = (tuple(overrides or ()), tuple(os.environ.get(v) for v in _ENV_READ), _conf_stamp())
    if key not in _LOADED:
        _LOADED[key] = _load_config(list(overrides or ()))
    return copy.deepcopy(_LOADED[key])


@functools.cache
def _schema():
    """The structured schema of :class:`Config`, built once per process (~0.1 s); merges copy it."""
    from omegaconf import OmegaConf

    return OmegaConf.structured(Config)


def _load_config(overrides: list[str]) -> Config:
    from omegaconf import OmegaConf
    from omegaconf.errors import ConfigKeyError, OmegaConfBaseException, ValidationError

    raw = compose(overrides)
    try:
        merged = OmegaConf.merge(_schema(), raw)  # merge copies its inputs
        OmegaConf.resolve(merged)
        cfg = OmegaConf.to_object(merged)
    except ConfigKeyError as exc:
        key = getattr(exc, "full_key", None) or _one_line(exc)
        raise ConfigError(_unknown_key_message(key)) from None
    except ValidationError as exc:
        key = getattr(exc, "full_key", None)
        detail = _one_line(exc).split(" full_key:")[0]
        where = f"'{key}': " if key else ""
        raise ConfigError(f"invalid value for {where}{detail}") from None
    except OmegaConfBaseException as exc:
        raise ConfigError(f"bad config: {_one_line(exc).split(' full_key:')[0]}") from None
    validate_values(cfg)
    validate_cross(cfg)
    _validate(cfg)
    return cfg


def _validate(cfg: Config) -> None:
    """Semantic checks a schema cannot express (each number's own range is its declared rule, checked first)."""
    if cfg.irl.lr_schedule not in ("constant", "cosine"):
        raise ConfigError(f"irl.lr_schedule must be constant or cosine, got {cfg.irl.lr_schedule!r}")
    if len(cfg.scene.polygon) < 3:
        raise ConfigError(f"scene.polygon of scene '{cfg.scene.name}' needs at least 3 vertices")
    unknown = [s for s in cfg.goed.scenes if s not in cfg.data.dt]
    if unknown:
        raise ConfigError(
            f"goed.scenes names {unknown} with no sampling interval in data.dt "
            f"(known: {', '.join(sorted(cfg.data.dt))})"
        )


def added_at_default(saved: dict[str, Any], now: dict[str, Any]) -> list[str]:
    """The dotted keys of ``now`` that ``saved`` lacks (idc gained them after ``saved`` was written) and that
    are at their :class:`Config` default, which keeps the behaviour of before the key existed."""
    a, b, d = flatten(saved), flatten(now), flatten(to_dict(Config()))
    return sorted(k for k in b if k not in a and k in d and b[k] == d[k])


def changed_keys(saved: dict[str, Any], now: dict[str, Any], allowed: tuple[str, ...] = ()) -> list[str]:
    """The dotted keys whose values differ between two :func:`to_dict` configs, except those matching a
    pattern of ``allowed`` (``"algo.max_iterations"``, or ``"paths.*"`` for a whole section) and those of
    :func:`added_at_default` (a saved config from before the key existed)."""
    import fnmatch

    a, b = flatten(saved), flatten(now)
    added = set(added_at_default(saved, now))
    keys = sorted(k for k in set(a) | set(b) if a.get(k, "<absent>") != b.get(k, "<absent>") and k not in added)
    return [k for k in keys if not any(fnmatch.fnmatchcase(k, pat) for pat in allowed)]


def to_dict(cfg: Config) -> dict[str, Any]:
    """A plain, YAML/JSON-friendly dict of a :class:`Config` (enums as their values)."""

    def conv(v):
        if isinstance(v, enum.Enum):
            return v.value
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        return v

    return conv(dataclasses.asdict(cfg))


def to_yaml(cfg: Config) -> str:
    from omegaconf import OmegaConf

    return OmegaConf.to_yaml(OmegaConf.create(to_dict(cfg)))


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}`` (lists kept as values), for MLflow params."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out
