"""User maps: a ROS map_server map (PGM + YAML) as a world for training or evaluation.

The YAML fields are map_server's: image, resolution (m/pixel), origin [x, y, yaw],
occupied_thresh, free_thresh, negate (default 0). Unknown pixels count as occupied. The grid
uses the map's resolution; the map is padded to a square with a one-cell occupied frame, so that
rays and robots stay inside. Start and goal are given in the map frame (metres), or drawn from
the largest reachable free region.
"""

from __future__ import annotations

import math
import os
from typing import Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from envs.config import ConfigError, EnvConfig
from envs.worlds import WorldBank, finish_world, stack_bank


class MapError(ValueError):
    """A user map cannot be used; the message names the file and the problem."""


def _read_yaml(path):
    import yaml

    if not os.path.isfile(path):
        raise MapError(f"map YAML not found: {path}")
    try:
        with open(path) as f:
            meta = yaml.safe_load(f)
    except yaml.YAMLError as e:
        raise MapError(f"map YAML {path}: not valid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(meta, dict):
        raise MapError(f"map YAML {path}: expected a mapping of map_server fields")
    for field in ("image", "resolution", "origin", "occupied_thresh", "free_thresh"):
        if field not in meta:
            raise MapError(f"map YAML {path}: missing field '{field}'")

    def num(field, lo, hi):
        v = meta[field]
        if not isinstance(v, (int, float)) or not lo <= v <= hi:
            raise MapError(f"map YAML {path}: field '{field}' must be a number in [{lo}, {hi}], "
                           f"got {v!r}")
        return float(v)

    res = num("resolution", 1e-3, 1.0)
    occ_t, free_t = num("occupied_thresh", 0.0, 1.0), num("free_thresh", 0.0, 1.0)
    if free_t >= occ_t:
        raise MapError(f"map YAML {path}: free_thresh ({free_t}) must be below occupied_thresh "
                       f"({occ_t})")
    origin = meta["origin"]
    if (not isinstance(origin, (list, tuple)) or len(origin) != 3
            or not all(isinstance(o, (int, float)) for o in origin)):
        raise MapError(f"map YAML {path}: field 'origin' must be [x, y, yaw], got {origin!r}")
    if abs(origin[2]) > 1e-9:
        raise MapError(f"map YAML {path}: field 'origin' has yaw {origin[2]}; rotated maps are "
                       f"not supported")
    negate = meta.get("negate", 0)
    if negate not in (0, 1):
        raise MapError(f"map YAML {path}: field 'negate' must be 0 or 1, got {negate!r}")
    image = os.path.join(os.path.dirname(os.path.abspath(path)), str(meta["image"]))
    return image, res, (float(origin[0]), float(origin[1])), occ_t, free_t, int(negate)


def load_occupancy(yaml_path):
    """(occupied grid [iy, ix] with row 0 at the bottom, resolution, origin xy)."""
    from PIL import Image

    image, res, origin, occ_t, free_t, negate = _read_yaml(yaml_path)
    if not os.path.isfile(image):
        raise MapError(f"map YAML {yaml_path}: image file not found: {image}")
    try:
        px = np.asarray(Image.open(image).convert("L"), dtype=np.float64)
    except Exception as e:  # PIL raises several types for unreadable images
        raise MapError(f"map image {image}: cannot be read ({e})") from None
    p = px / 255.0 if negate else (255.0 - px) / 255.0
    occupied = ~(p < free_t)  # occupied and unknown
    return occupied[::-1].copy(), res, origin


class MapWorld:
    """A user map as a one-world bank with its env config and map-frame conversions."""

    def __init__(self, yaml_path: str, cfg: EnvConfig = EnvConfig(),
                 start: Optional[Sequence[float]] = None, goal: Optional[Sequence[float]] = None,
                 seed: int = 0):
        occ, res, origin = load_occupancy(yaml_path)
        h, w = occ.shape
        n = max(h, w) + 2
        grid = np.ones((n, n), bool)
        grid[1:1 + h, 1:1 + w] = occ
        try:
            self.cfg = cfg.replace(arena_size=n * res, cell_size=res)
        except ConfigError as e:
            raise MapError(f"map {yaml_path}: {e}") from None
        self.origin = np.asarray(origin) - res  # map frame of the env's (0, 0)
        self.path = yaml_path
        if (start is None) != (goal is None):
            raise MapError(f"map {yaml_path}: give both a start and a goal, or neither")
        anchors = jnp.zeros((0, 4), jnp.float32)
        heading = math.nan
        if start is not None:
            s, g = self.to_env(start[:2]), self.to_env(goal[:2])
            anchors = jnp.asarray([[s[0], s[1], g[0], g[1]]], jnp.float32)
            heading = float(start[2]) if len(start) > 2 else math.nan
        c = self.cfg
        wld = jax.jit(lambda k, o, a: finish_world(k, c, o, a, (0.0 if start is not None else 2.0,
                                                                   1e9)))(
            jax.random.PRNGKey(seed), jnp.asarray(grid), anchors)
        if int(wld["n_pairs"]) == 0:
            raise MapError(f"map {yaml_path}: no free start: no two reachable free cells with "
                           f"{c.robot_radius + c.clearance:.2f} m clearance, at least 2 m apart")
        if start is not None:
            if not bool(jnp.all(wld["pairs"][0] == anchors[0])):
                raise MapError(f"map {yaml_path}: start {tuple(start[:2])} or goal "
                               f"{tuple(goal[:2])} is not in free space reachable by the robot")
            wld["pairs"] = jnp.broadcast_to(anchors, wld["pairs"].shape)
            wld["n_pairs"] = jnp.asarray(1, jnp.int32)
        wld["n_dynamic"] = jnp.asarray(0, jnp.int32)
        self.bank: WorldBank = stack_bank([{k: v[None] for k, v in wld.items()}],
                                          headings=np.array([heading]))

    def to_env(self, xy):
        return np.asarray(xy, float) - self.origin

    def to_map(self, xy):
        return np.asarray(xy, float) + self.origin
