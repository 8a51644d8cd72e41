# ZARA replay, the GOED-replay environment E_G (MODEL.md §8.7): the recorded pedestrians of
# scene.data_scene replay their tracks (they do not react); the target pedestrian of each episode is removed
# and the learner/robot takes its start, start velocity, goal and time-out T_j + replay_time_slack.
# Use with scene=zara01 or scene=zara02 (idc/envs/replay.py). Needs `idc data fetch`.
kind: zara_replay
replay_split: all          # all | train | val: target pedestrians of the GOED split (goed.seed, goed.val_fraction)
replay_order: uniform      # uniform: episode drawn from the env's generator at reset | cycle: seeded sweep
replay_time_slack: 4.0     # s: episode time-out = target's duration T_j + slack
robot_visible: false       # recorded people never react
