image: maze_1.pgm
resolution: 0.05
origin: [-10.0, -10.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
# Held-out evaluation map (envs/heldout_maps.py): never train on it.
family: maze
start: [-9.04, 9.04, -1.74]
goal: [9.04, -9.04]
