image: parking_0.pgm
resolution: 0.1
origin: [0.0, 0.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
# Held-out evaluation map (envs/heldout_maps.py): never train on it.
family: parking
start: [1.3, 18.7, 2.87]
goal: [18.7, 1.3]
