"""User maps: a ROS map_server map (PGM + YAML) as a world for training or evaluation.

The YAML fields are map_server's: image, resolution (m/pixel), origin [x, y, yaw],
occupied_thresh, free_thresh, negate (default 0). Unknown pixels count as occupied. The grid
uses the map's resolution; the map is padded to a square with a one-cell occupied frame, so that
rays and robots stay inside. Start and goal are given in the map frame (metres), or drawn from
the largest reachable free region.

Every problem with a map (a missing, damaged or absurd file, a bad field, no free space, a start
or goal in a wall or out of reach) raises MapError with a one-line message naming it.
"""

from __future__ import annotations

import functools
import math
import os
import warnings
from typing import Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from envs.config import ConfigError, EnvConfig
from envs.worlds import WorldBank, finish_world, stack_bank

# Pixels per side. Building a world's distance field costs O(side^3) (envs.grid.centre_distance):
# about 15 s for 2000 x 2000 on a CPU; 4096 keeps the worst case to minutes, not hours.
MAX_SIDE = 4096
MIN_EXTENT = 2.0  # metres: random starts and goals are at least 2 m apart
MAX_YAML_BYTES = 1 << 16  # a map_server YAML holds a few lines
# The YAML resolution range: EnvConfig.cell_size's (envs/config.py validate).
RES_RANGE = (0.01, 0.5)


class MapError(ValueError):
    """A user map cannot be used; the message names the file and the problem."""


def _short(v, n: int = 60) -> str:
    """repr(v) on one line, cut to n characters (a fuzzed field can be a huge structure)."""
    r = " ".join(repr(v).split())
    return r if len(r) <= n else r[: n - 3] + "..."


def _first_line(e: Exception) -> str:
    lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
    return (lines[0] if lines else type(e).__name__)[:200]


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _read_yaml(path):
    import yaml

    if not os.path.isfile(path):
        raise MapError(f"map YAML not found: {path}")
    if os.path.getsize(path) > MAX_YAML_BYTES:
        raise MapError(f"map YAML {path}: {os.path.getsize(path):,} bytes is not a map_server "
                       f"YAML (a few lines; at most {MAX_YAML_BYTES:,} bytes are read)")
    try:  # bytes: yaml detects the encoding and reports undecodable text as a YAMLError
        with open(path, "rb") as f:
            meta = yaml.safe_load(f)
    except Exception as e:  # YAMLError, and RecursionError for absurdly nested input
        raise MapError(f"map YAML {path}: not valid YAML ({_first_line(e)})") from None
    if not isinstance(meta, dict):
        raise MapError(f"map YAML {path}: expected a mapping of map_server fields, got "
                       f"{type(meta).__name__}")
    for field in ("image", "resolution", "origin", "occupied_thresh", "free_thresh"):
        if field not in meta:
            raise MapError(f"map YAML {path}: missing field '{field}'")

    def num(field, lo, hi):
        v = meta[field]
        if not _is_num(v) or not lo <= v <= hi:
            raise MapError(f"map YAML {path}: field '{field}' must be a number in [{lo}, {hi}], "
                           f"got {_short(v)}")
        return float(v)

    if not isinstance(meta["image"], str) or not meta["image"].strip():
        raise MapError(f"map YAML {path}: field 'image' must name the image file, got "
                       f"{_short(meta['image'])}")
    res = num("resolution", *RES_RANGE)
    occ_t, free_t = num("occupied_thresh", 0.0, 1.0), num("free_thresh", 0.0, 1.0)
    if free_t >= occ_t:
        raise MapError(f"map YAML {path}: free_thresh ({free_t}) must be below occupied_thresh "
                       f"({occ_t})")
    origin = meta["origin"]
    if (not isinstance(origin, (list, tuple)) or len(origin) != 3
            or not all(_is_num(o) and math.isfinite(o) for o in origin)):
        raise MapError(f"map YAML {path}: field 'origin' must be [x, y, yaw] (finite numbers), "
                       f"got {_short(origin)}")
    if abs(origin[2]) > 1e-9:
        raise MapError(f"map YAML {path}: field 'origin' has yaw {origin[2]}; rotated maps are "
                       f"not supported")
    negate = meta.get("negate", 0)
    if isinstance(negate, bool) or negate not in (0, 1):
        raise MapError(f"map YAML {path}: field 'negate' must be 0 or 1, got {_short(negate)}")
    image = os.path.join(os.path.dirname(os.path.abspath(path)), meta["image"])
    return image, res, (float(origin[0]), float(origin[1])), occ_t, free_t, int(negate)


def load_occupancy(yaml_path):
    """(occupied grid [iy, ix] with row 0 at the bottom, resolution, origin xy)."""
    from PIL import Image

    image, res, origin, occ_t, free_t, negate = _read_yaml(yaml_path)
    if not os.path.isfile(image):
        raise MapError(f"map YAML {yaml_path}: image file not found: {image}")
    try:
        with warnings.catch_warnings():  # the size is checked below, before decoding
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            im = Image.open(image)
    except Image.DecompressionBombError as e:  # a header claiming > 179 M pixels
        raise MapError(f"map image {image}: too large ({_first_line(e)}); at most {MAX_SIDE} x "
                       f"{MAX_SIDE} pixels are supported") from None
    except Exception as e:  # PIL raises several types for unreadable images
        raise MapError(f"map image {image}: cannot be read ({_first_line(e)})") from None
    with im:
        w, h = im.size
        if not (1 <= w <= MAX_SIDE and 1 <= h <= MAX_SIDE):
            raise MapError(f"map image {image}: {w} x {h} pixels; at most {MAX_SIDE} x "
                           f"{MAX_SIDE} are supported (crop the map's unknown border)")
        try:
            if im.mode.startswith("I"):  # 16-bit greyscale (PGM maxval > 255, 16-bit PNG)
                px = np.clip(np.asarray(im, dtype=np.float64), 0, 65535) * (255.0 / 65535.0)
            else:
                px = np.asarray(im.convert("L"), dtype=np.float64)
        except Exception as e:  # truncated or corrupt pixel data
            raise MapError(f"map image {image}: cannot be read ({_first_line(e)})") from None
    if px.shape != (h, w):
        raise MapError(f"map image {image}: cannot be read (decoded {px.shape}, header says "
                       f"{h} x {w})")
    p = px / 255.0 if negate else (255.0 - px) / 255.0
    occupied = ~(p < free_t)  # occupied and unknown
    return occupied[::-1].copy(), res, origin


@functools.lru_cache(maxsize=16)
def _finisher(cfg: EnvConfig, pair_lo: float):
    """finish_world jitted once per config and minimum pair distance (and, by jit, per grid
    shape), so that loading many maps compiles once."""
    return jax.jit(lambda k, o, a: finish_world(k, cfg, o, a, (pair_lo, 1e9)))


def _point(p, what: str, path: str, sizes: Sequence[int]) -> np.ndarray:
    """A start (x, y[, yaw]) or goal (x, y) as floats; x, y finite, yaw finite or NaN (NaN: a
    random heading)."""
    try:
        a = np.asarray(p, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        a = None
    if a is None or a.size not in sizes:
        names = "(x, y)" if sizes == (2,) else "(x, y) or (x, y, yaw)"
        raise MapError(f"map {path}: the {what} must be {names} in metres, got {_short(p)}")
    if not np.isfinite(a[:2]).all() or (a.size > 2 and np.isinf(a[2])):
        raise MapError(f"map {path}: the {what} must be finite numbers, got {_short(p)}")
    return a


class MapWorld:
    """A user map as a one-world bank with its env config and map-frame conversions."""

    def __init__(self, yaml_path: str, cfg: EnvConfig = EnvConfig(),
                 start: Optional[Sequence[float]] = None, goal: Optional[Sequence[float]] = None,
                 seed: int = 0):
        occ, res, origin = load_occupancy(yaml_path)
        h, w = occ.shape
        if max(h, w) * res < MIN_EXTENT:
            raise MapError(f"map {yaml_path}: {w} x {h} pixels at {res} m/pixel is "
                           f"{w * res:.2f} m x {h * res:.2f} m; a map must span at least "
                           f"{MIN_EXTENT:g} m")
        # The occupied frame, and enough occupied padding for the world generator: more than
        # 2 m across (EnvConfig.arena_size) and at least 4 cells per start/goal pair it draws.
        n = max(max(h, w) + 2, int(MIN_EXTENT / res) + 1,
                math.isqrt(4 * cfg.pairs_per_world - 1) + 1)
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
            start = _point(start, "start", yaml_path, (2, 3))
            goal = _point(goal, "goal", yaml_path, (2,))
            lo, hi = np.asarray(origin), np.asarray(origin) + res * np.array([w, h])
            for what, q in (("start", start[:2]), ("goal", goal)):
                if not np.all((q >= lo) & (q <= hi)):
                    raise MapError(f"map {yaml_path}: {what} {tuple(q.tolist())} lies outside "
                                   f"the map (x in [{lo[0]:g}, {hi[0]:g}], y in [{lo[1]:g}, "
                                   f"{hi[1]:g}] m)")
            d = float(np.hypot(*(goal - start[:2])))
            if d <= cfg.goal_radius:
                raise MapError(f"map {yaml_path}: start and goal are {d:.2f} m apart, within "
                               f"the goal radius (env.goal_radius = {cfg.goal_radius} m)")
            s, g = self.to_env(start[:2]), self.to_env(goal)
            anchors = jnp.asarray([[s[0], s[1], g[0], g[1]]], jnp.float32)
            heading = float(start[2]) if start.size > 2 else math.nan
        c = self.cfg
        wld = _finisher(c, 0.0 if start is not None else MIN_EXTENT)(
            jax.random.PRNGKey(seed), jnp.asarray(grid), anchors)
        wld = dict(wld)
        if int(wld["n_pairs"]) == 0:
            raise MapError(f"map {yaml_path}: no free start: no two reachable free cells with "
                           f"{c.robot_radius + c.clearance:.2f} m clearance, at least 2 m apart")
        if start is not None:
            if not bool(jnp.all(wld["pairs"][0] == anchors[0])):
                raise MapError(f"map {yaml_path}: start {tuple(start[:2].tolist())} or goal "
                               f"{tuple(goal.tolist())} is not in free space reachable by the "
                               f"robot (at least {c.robot_radius + c.clearance:.2f} m from "
                               f"walls and unknown cells, both in the largest free region)")
            wld["pairs"] = jnp.broadcast_to(anchors, wld["pairs"].shape)
            wld["n_pairs"] = jnp.asarray(1, jnp.int32)
        wld["n_dynamic"] = jnp.asarray(0, jnp.int32)
        self.bank: WorldBank = stack_bank([{k: v[None] for k, v in wld.items()}],
                                          headings=np.array([heading]))

    def to_env(self, xy):
        return np.asarray(xy, float) - self.origin

    def to_map(self, xy):
        return np.asarray(xy, float) + self.origin


SUITE_FILE = "suite.json"
MAX_SUITE_BYTES = 1 << 20


def read_suite(path: str) -> list:
    """The maps of an evaluation suite, in order: dicts of name, family, yaml (a path), start
    (x, y, yaw) and goal (x, y), in each map's own frame.

    `path` is a suite file (JSON: {"maps": [{"map": "a.yaml", "start": [x, y, yaw],
    "goal": [x, y], "family": "office", "name": "a"}, ...]}, or the list alone; map paths are
    relative to the file; family and name are optional), a folder holding suite.json, or a
    folder of map YAMLs (*.yaml, *.yml) each with the extra keys `start` and `goal` (and
    optionally `family`), as envs/heldout_maps.py writes them. Problems raise MapError with a
    one-line message; the maps themselves are checked when they are loaded (MapWorld)."""
    import json

    if os.path.isdir(path) and os.path.isfile(os.path.join(path, SUITE_FILE)):
        path = os.path.join(path, SUITE_FILE)
    if os.path.isdir(path):
        names = sorted(f for f in os.listdir(path) if f.lower().endswith((".yaml", ".yml")))
        if not names:
            raise MapError(f"map suite {path}: no map YAML (*.yaml) and no {SUITE_FILE} in it")
        import yaml

        raw = []
        for f in names:
            y = os.path.join(path, f)
            _read_yaml(y)  # a map_server YAML at all, with one-line errors
            with open(y, "rb") as fh:
                meta = yaml.safe_load(fh)
            if "start" not in meta or "goal" not in meta:
                raise MapError(f"map {y}: no start and goal for the suite: add `start: [x, y, "
                               f"yaw]` and `goal: [x, y]` to the YAML, or list the map in a "
                               f"{SUITE_FILE}")
            raw.append(dict(map=f, start=meta["start"], goal=meta["goal"],
                            family=meta.get("family", "-")))
        base = path
    else:
        if not os.path.isfile(path):
            raise MapError(f"map suite not found: {path}")
        if os.path.getsize(path) > MAX_SUITE_BYTES:
            raise MapError(f"map suite {path}: {os.path.getsize(path):,} bytes; at most "
                           f"{MAX_SUITE_BYTES:,} are read")
        try:
            with open(path, "rb") as fh:
                doc = json.load(fh)
        except Exception as e:  # JSONDecodeError, UnicodeDecodeError, RecursionError
            raise MapError(f"map suite {path}: not valid JSON ({_first_line(e)})") from None
        raw = doc.get("maps") if isinstance(doc, dict) else doc
        if not isinstance(raw, list):
            raise MapError(f"map suite {path}: expected a list of maps or {{\"maps\": [...]}}, "
                           f"got {_short(doc)}")
        if not raw:
            raise MapError(f"map suite {path}: lists no maps")
        base = os.path.dirname(os.path.abspath(path))
    out, seen = [], set()
    for i, e in enumerate(raw):
        where = f"map suite {path}: entry {i + 1}"
        if not isinstance(e, dict):
            raise MapError(f"{where}: expected a mapping with 'map', 'start' and 'goal', got "
                           f"{_short(e)}")
        for field in ("map", "start", "goal"):
            if field not in e:
                raise MapError(f"{where}: missing field '{field}'")
        if not isinstance(e["map"], str) or not e["map"].strip():
            raise MapError(f"{where}: field 'map' must name a map YAML, got {_short(e['map'])}")
        y = os.path.join(base, e["map"])
        start = _point(e["start"], "start", y, (2, 3))
        goal = _point(e["goal"], "goal", y, (2,))
        name = e.get("name", os.path.splitext(os.path.basename(e["map"]))[0])
        family = e.get("family", "-")
        for field, v in (("name", name), ("family", family)):
            if not isinstance(v, str) or not v.strip() or len(v) > 80:
                raise MapError(f"{where}: field '{field}' must be a short text, got {_short(v)}")
        if name in seen:
            raise MapError(f"{where}: the name {name!r} is used twice")
        seen.add(name)
        out.append(dict(name=name, family=family, yaml=y, start=tuple(start.tolist()),
                        goal=tuple(goal.tolist())))
    return out
