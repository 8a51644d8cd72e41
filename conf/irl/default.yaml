# MEDIRL / CIIRL (MODEL.md §8).
rounds: 480
lr: 5.0e-5
weight_decay: 1.0e-4
hidden: [128, 128, 128]
reward_steps: 10
batch: 512
