# Evaluation (MODEL.md §11.1): every policy faces the same seeded episodes in every scene.
repeats: 100
scenes: [eth, corridor]
seed: 1000
