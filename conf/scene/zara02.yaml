# ZARA02 (UCY "crowds_zara02", MODEL.md §8.6-§8.7): the walkable box fitted to the recorded positions
# (min/max +- goed.box_pad = 0.2 m). With crowd=zara_replay the box is re-fitted from the fetched data
# (idc/envs/replay.py; tests check it equals this polygon) and every episode brings its own start, goal and
# time-out (the removed target pedestrian's); start/goal/t_max/n_pedestrians below serve the simulated
# crowds (random_walk, social_force) in the same box: n = the mean number of people present per frame (9.2).
name: zara02
kind: polygon
polygon: [[-0.557791, -0.473743], [15.758423, -0.473743], [15.758423, 14.142744], [-0.557791, 14.142744]]
waypoints: []
start: [1.0, 6.0]
goal: [14.5, 6.0]
n_pedestrians: 9
t_max: 45.0
data_scene: zara02
