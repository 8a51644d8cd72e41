# ADM-RL baseline: the point mass with velocity actions at 0.4 s, trained with A2C (MODEL.md §5.2).
defaults:
  - a2c
  - override /robot@_global_.robot: point_mass
  - _self_
name: a2c
