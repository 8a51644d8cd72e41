# Goal-oriented expert demonstrations (MODEL.md §8.6).
scenes: [zara01, zara02] # ETH/UCY scenes the experts come from (each needs data.dt)
min_frames: 8          # tracks shorter than this many frames are dropped
min_displacement: 2.0  # tracks moving less than this from start to goal are dropped [m]
box_pad: 0.2           # margin of the walkable box fitted to the tracks [m]
val_fraction: 0.2      # share of pedestrians held out as the val split
seed: 0                # seed of the train/val split
