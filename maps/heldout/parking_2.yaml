image: parking_2.pgm
resolution: 0.1
origin: [-3.7, -15.25, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
# Held-out evaluation map (envs/heldout_maps.py): never train on it.
family: parking
start: [-2.4, 3.45, 2.71]
goal: [15.0, -13.95]
