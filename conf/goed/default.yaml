# Goal-oriented expert demonstrations (MODEL.md §8.6).
scenes: [zara01, zara02]
min_frames: 8
min_displacement: 2.0
box_pad: 0.2
val_fraction: 0.2
seed: 0
