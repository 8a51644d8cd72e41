# Scene 1 (MODEL.md §10.3): L-shaped 21.6 m x 17.4 m plaza with the 15.5 m x 7.7 m commercial block in the
# lower-left corner; 15 pedestrians.
name: eth
kind: polygon
polygon: [[0.0, 7.7], [15.5, 7.7], [15.5, 0.0], [21.6, 0.0], [21.6, 17.4], [0.0, 17.4]]
waypoints: [[16.5, 8.7]]
start: [18.5, 1.0]
goal: [2.0, 15.5]
n_pedestrians: 15
t_max: 90.0
