# PPO (torchrl ClipPPOLoss) with the same networks, for comparison with A2C.
defaults:
  - a2c
  - _self_
name: ppo
lr: 3.0e-4
epochs: 4
minibatches: 6
normalize_advantage: true
