# Evaluation (MODEL.md §11.1): every policy faces the same seeded episodes in every scene (paired).
repeats: 100           # paired episodes per policy and cell (condition x scene)
scenes: [eth, corridor] # simulated scenes evaluated
seed: 1000             # base seed of the episodes
# Learned policies (names in policy_paths) and the scripted baselines (goal_pd, social_force, orca: ORCA on the
# robot of `robot` (the FMWR via a velocity-tracking torque controller), orca_pm: ORCA on the point mass).
policies: [idc_sran, idc, adm_rl, goal_pd, social_force, orca, orca_pm]
policy_paths:
  # the runs of the labelled-deviation recipe (conf/algo/ppo_fast.yaml) that `dvc repro` / `make demo` train;
  # when outputs/ lacks them, the shipped copies in models/rl/ are used (idc/shipped.py)
  idc_sran: ${paths.outputs}/rl/idc_sran-eth-social_force-ppo-fast/policy.pt  # algo=ppo_fast (R_f on)
  idc: ${paths.outputs}/rl/idc-eth-social_force-ppo-fast/policy.pt           # + reward.force=false ("IDC")
  adm_rl: ${paths.outputs}/rl/adm_rl-eth-social_force-ppo-fast/policy.pt     # algo=adm_fast (point mass)
  # the paper-literal runs (algo=a2c / algo=adm on the random-walk TE), e.g. --policies idc_sran_paper:
  idc_sran_paper: ${paths.outputs}/rl/idc_sran-eth-random_walk/policy.pt # algo=a2c (the paper's IDC-SRAN)
  idc_paper: ${paths.outputs}/rl/idc-eth-random_walk/policy.pt # algo=a2c reward.force=false
  adm_rl_paper: ${paths.outputs}/rl/adm_rl-eth-random_walk/policy.pt # algo=adm
# Conditions (idc/eval/conditions.py): reactive (social-force pedestrians that see the robot), blind (the same
# pedestrians ignoring it) and replay (recorded ETH/UCY people), e.g. --conditions reactive,blind,replay.
conditions: [reactive]
replay_scenes: [zara01, zara02]  # replay: ETH/UCY scenes of the fetched data (idc data fetch)
replay_file: null      # replay: one ETH/UCY file instead (4- or 8-column), `idc eval --replay FILE`
replay_dt: null        # seconds per frame step of replay_file (null: known from its name, e.g. eth 0.667 s)
replay_min_length: 6.0 # replay: robot start-goal pairs along and across the main flow, at least this long [m]
replay_speed: 0.6      # replay: time-out = start-goal distance / replay_speed + crowd.replay_time_slack [s]
fair_margin: 0.2       # fair episodes: nobody within r_R + r_P + fair_margin of the start or goal at t = 0 ...
fair_horizon: 1.0      # ... and for this many seconds of crowd motion (idc/eval/fairness.py)
fair_attempts: 50      # candidate crowds or tasks per episode before the cell is declared unfair
density: []            # density stress test: scene density_scene with the blind crowd at these sizes, e.g. [5,10,15,25]
density_scene: eth     # scene of the density stress test
oracle: true           # space-time oracle (knows the crowd's future) in the blind and replay cells
oracle_params: {}      # idc/controllers/oracle.py OracleParams, e.g. {beam: 2000}
orca: {}               # ORCA baseline (idc/controllers/orca.py OrcaParams), e.g. {time_horizon: 3.0}
task: fixed            # fixed: the scene's start and goal (MODEL.md §10.3) | random: random start and goal
workers: 0             # worker processes; 0 = all available cores
batch_size: 25         # episodes stepped together in one simulator (one work unit; fixes the results)
timing_period: 0.2     # time a single-robot decision (state assembly + policy forward) every 0.2 s; 0 = off
timing_episodes: 10    # ... in the first 10 episodes of each (condition, scene, policy) (timing costs ~15 %: bench/bench_eval.py)
dt_log: 0.4            # common acceleration sampling period [s] (A38); the native step is reported too
n_boot: 2000           # bootstrap resamples for the 95% CIs of means
figures: true          # write the per-cell figures
figure_episode: 0      # the episode of the per-episode figures and the GIF
closeups: 4            # episodes in the interaction close-ups (Fig. 16)
gif: true              # write one animated GIF per policy and cell
gif_dt: 0.2            # simulated seconds per GIF frame
gif_fps: 10            # GIF frames per second
sf_robot: {}           # social-force robot parameters (idc/controllers/sf_robot.py SFRobotParams), e.g. {A: 2000}
