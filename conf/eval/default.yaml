# Evaluation (MODEL.md §11.1): every policy faces the same seeded episodes in every scene (paired).
repeats: 100
scenes: [eth, corridor]
seed: 1000
# Learned policies (names in policy_paths) and the two scripted baselines (goal_pd, social_force).
policies: [idc_sran, idc, adm_rl, goal_pd, social_force]
policy_paths:
  # the runs of the labelled-deviation recipe (conf/algo/ppo_fast.yaml) that `dvc repro` / `make demo` train;
  # when outputs/ lacks them, the shipped copies in models/rl/ are used (idc/shipped.py)
  idc_sran: ${paths.outputs}/rl/idc_sran-eth-social_force-ppo-fast/policy.pt  # algo=ppo_fast (R_f on)
  idc: ${paths.outputs}/rl/idc-eth-social_force-ppo-fast/policy.pt           # + reward.force=false ("IDC")
  adm_rl: ${paths.outputs}/rl/adm_rl-eth-social_force-ppo-fast/policy.pt     # algo=adm_fast (point mass)
  # the paper-literal runs (algo=a2c / algo=adm on the random-walk TE), e.g. --policies idc_sran_paper:
  idc_sran_paper: ${paths.outputs}/rl/idc_sran-eth-random_walk/policy.pt
  idc_paper: ${paths.outputs}/rl/idc-eth-random_walk/policy.pt
  adm_rl_paper: ${paths.outputs}/rl/adm_rl-eth-random_walk/policy.pt
crowd: social_force    # evaluation crowd in both scenes (A34); zara_replay replays recorded ZARA tracks
task: fixed            # fixed: the scene's start and goal (MODEL.md §10.3) | random: random start and goal
workers: 0             # worker processes; 0 = all available cores
batch_size: 25         # episodes stepped together in one simulator (one work unit; fixes the results)
timing_period: 0.2     # time a single-robot decision (state assembly + policy forward) every 0.2 s; 0 = off
dt_log: 0.4            # common acceleration sampling period [s] (A38); the native step is reported too
n_boot: 2000           # bootstrap resamples for the 95% CIs of means
figures: true
figure_episode: 0      # the episode of the per-episode figures and the GIF
closeups: 4            # episodes in the interaction close-ups (Fig. 16)
gif: true
gif_dt: 0.2            # simulated seconds per GIF frame
gif_fps: 10
sf_robot: {}           # social-force robot parameters (idc/envs/sf_robot.py SFRobotParams), e.g. {A: 2000}
