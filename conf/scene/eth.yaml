# Scene 1 (MODEL.md §10.3): L-shaped 21.6 m x 17.4 m plaza with the 15.5 m x 7.7 m commercial block in the
# lower-left corner; 15 pedestrians.
name: eth              # scene name (run names, outputs/irl/<name>/)
kind: polygon          # polygon: scene.polygon lists the vertices | box: [xmin, ymin, xmax, ymax]
polygon: [[0.0, 7.7], [15.5, 7.7], [15.5, 0.0], [21.6, 0.0], [21.6, 17.4], [0.0, 17.4]] # walkable polygon, counter-clockwise vertices [m]
waypoints: [[16.5, 8.7]] # routing waypoints around the corner (guidance=route, pedestrians)
start: [18.5, 1.0]     # the robot's fixed-task start [m]
goal: [2.0, 15.5]      # the robot's fixed-task goal [m]
n_pedestrians: 15      # crowd size
t_max: 90.0            # episode time-out [s]
