"""Classical baselines of the paper (section IV): RRT* + DWA, and an optimistic replanning
planner in the manner of FAR Planner. Plain NumPy, driven by the JAX env from a host loop.

    from ctsac_jax.planners import PLANNERS, run_episode
    result = run_episode("far", env, bank, world, key, max_steps=1000)

Without the env: planner = PLANNERS[name](env_cfg, seed); planner.reset(goal_xy);
(v, w) = planner.act(pose, ranges, angles), pose = (x, y, theta[, v, w]), ranges at robot-frame
beam angles (envs.lidar.beam_angles). Planners see only pose, goal and scans.
"""

from ctsac_jax.planners.dwa import DWA, DWAParams
from ctsac_jax.planners.episode import PLANNERS, env_functions, run_episode
from ctsac_jax.planners.far import FARParams, FARPlanner
from ctsac_jax.planners.follower import FollowParams, PathFollower
from ctsac_jax.planners.grid_search import GridGraph, grid_path
from ctsac_jax.planners.observed_map import MapParams, ObservedMap
from ctsac_jax.planners.rrt_star import RRTParams, rrt_star, shortcut
from ctsac_jax.planners.rrt_star_dwa import RRTStarDWA

__all__ = ["PLANNERS", "run_episode", "env_functions", "RRTStarDWA", "FARPlanner", "DWA",
           "DWAParams", "FARParams", "FollowParams", "MapParams", "ObservedMap", "PathFollower",
           "GridGraph", "grid_path", "RRTParams", "rrt_star", "shortcut"]
