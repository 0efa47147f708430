image: maze_2.pgm
resolution: 0.1
origin: [-3.7, -15.25, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
# Held-out evaluation map (envs/heldout_maps.py): never train on it.
family: maze
start: [-2.54, 3.59, 1.33]
goal: [15.14, -14.09]
