# @package _global_
# The paper's budgets.
profile_name: paper    # the profile's name (run records, MLflow params)
algo:                  # RL (idc rl train): the paper's budgets (MODEL.md §9: 3000 frames/update, cap 2000)
  frames_per_batch: 3000
  max_iterations: 2000
rl: {}                 # the run-level settings of conf/config.yaml (the key is in every profile: dvc.yaml names it)
irl:                   # IRL (idc irl train): 480 rounds (MODEL.md §8.7, A23) of 2 learner updates of 3000 decisions
  rounds: 480          # (labelled deviation: §8.7 proposes 5 updates per round; 2 keep 480 rounds near an hour
  rl_iterations: 2     #  on 2 cores; irl.rl_iterations=5 is the §8.7 setting)
  rl_steps: 50
  goed_envs: 21
  te_envs: 18
  sample_goed: 16
  sample_te: 8
eval:                  # evaluation (idc eval): Table 1's 100 runs per (scene, method), MODEL.md §11.1
  repeats: 100
