# Scene 2 (MODEL.md §10.3): 12 m x 8.5 m corridor, 10 pedestrians.
name: corridor
kind: polygon
polygon: [[0.0, 0.0], [12.0, 0.0], [12.0, 8.5], [0.0, 8.5]]
waypoints: []
start: [1.0, 1.0]
goal: [11.0, 7.5]
n_pedestrians: 10
t_max: 45.0
