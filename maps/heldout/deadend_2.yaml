image: deadend_2.pgm
resolution: 0.1
origin: [-3.7, -15.25, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
# Held-out evaluation map (envs/heldout_maps.py): never train on it.
family: deadend
start: [15.0, -13.95, -0.81]
goal: [-2.4, 3.45]
