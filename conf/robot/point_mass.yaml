# ADM-RL point mass (MODEL.md §5.2): velocity actions at env.adm_decision_dt, no dynamics; mode "adm".
defaults:
  - fmwr
  - _self_
kind: point_mass
