"""Fuzzed ROS maps (issue 11): every bad PGM / YAML map, start or goal gives a MapError whose
message is one line naming the problem; none crashes inside numpy, PIL or XLA, and none hangs
(the image size is bounded before decoding)."""

import math
import os
import tempfile

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from PIL import Image
from scipy import ndimage

from envs import maps
from envs.maps import MapError, MapWorld, load_occupancy

FUZZ = settings(max_examples=40, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
GOOD = dict(image="m.pgm", resolution=0.1, origin=[0.0, 0.0, 0.0], occupied_thresh=0.65,
            free_thresh=0.196, negate=0)


def write(folder, image=None, meta=None, yaml_text=None):
    """m.yaml (from meta, or raw text / bytes) beside m.pgm (an array, or raw bytes)."""
    if isinstance(image, np.ndarray):
        Image.fromarray(image).save(os.path.join(folder, "m.pgm"))
    elif image is not None:
        with open(os.path.join(folder, "m.pgm"), "wb") as f:
            f.write(image)
    if yaml_text is None:
        yaml_text = yaml.safe_dump(dict(GOOD) if meta is None else meta)
    with open(os.path.join(folder, "m.yaml"), "wb") as f:
        f.write(yaml_text.encode() if isinstance(yaml_text, str) else yaml_text)
    return os.path.join(folder, "m.yaml")


def outcome(fn, *args, **kw):
    """('ok', result) or ('error', message); any exception but MapError fails the test, and a
    MapError's message must be one short line."""
    try:
        return "ok", fn(*args, **kw)
    except MapError as e:
        msg = str(e)
        assert msg and "\n" not in msg and len(msg) < 400, repr(msg)
        return "error", msg


def room(n=80):
    img = np.full((n, n), 254, np.uint8)  # free
    img[:2], img[-2:], img[:, :2], img[:, -2:] = 0, 0, 0, 0
    return img


# ---- the image: truncated, empty, wrong magic, absurd sizes -----------------------------------
@st.composite
def pgm_files(draw):
    magic = draw(st.sampled_from([b"P5", b"P2", b"P6", b"P4", b"P7", b"PX", b"", b"\x89PNG"]))
    w = draw(st.one_of(st.integers(-2, 40), st.sampled_from([0, 4097, 5000, 10**5, 10**9])))
    h = draw(st.one_of(st.integers(-2, 40), st.sampled_from([0, 4097, 10**5])))
    maxval = draw(st.sampled_from([0, 1, 100, 255, 256, 65535, 65536]))
    head = magic + b"\n%d %d\n%d\n" % (w, h, maxval)
    need = max(w, 0) * max(h, 0) * (2 if maxval > 255 else 1)
    if draw(st.booleans()) and 0 < need <= 4000:  # the whole body, maybe truncated
        body = draw(st.binary(min_size=need, max_size=need))
        body = body[: draw(st.integers(0, need))]
    else:
        body = draw(st.binary(max_size=64))
    return head + body


@pytest.mark.fault
@FUZZ
@given(data=st.one_of(pgm_files(), st.binary(max_size=64)))
@example(data=b"")  # an empty file
@example(data=b"P5\n100000 100000\n255\n" + bytes(10))  # absurd header, no data
@example(data=b"P5\n30 20\n255\n" + bytes(100))  # truncated
def test_fuzzed_images(data):
    with tempfile.TemporaryDirectory() as d:
        kind, res = outcome(load_occupancy, write(d, image=data))
    if kind == "ok":
        occ, r, origin = res
        assert occ.dtype == bool and occ.ndim == 2 and 1 <= min(occ.shape)
        assert max(occ.shape) <= maps.MAX_SIDE
    else:
        assert "map image" in res  # names the file as the image
    if data.startswith(b"P5\n100000 100000"):
        assert "too large" in res or "at most" in res


# ---- the YAML: wrong types, missing fields, junk text -------------------------------------------
junk = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                 st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
                 st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4),
                 st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


@st.composite
def yaml_metas(draw):
    meta = {}
    for k, v in GOOD.items():
        choice = draw(st.integers(0, 3))  # keep, drop, junk, junk
        if choice == 0:
            meta[k] = v
        elif choice >= 2:
            meta[k] = draw(junk)
    if draw(st.booleans()):  # a number near the edge of its range
        meta[draw(st.sampled_from(sorted(GOOD)))] = draw(st.sampled_from(
            [0, 0.0, -0.0, -0.05, 1e-9, 0.5, 0.51, 1.0, 1e300, -1e300, float("nan")]))
    return meta


@pytest.mark.fault
@FUZZ
@given(meta=yaml_metas())
@example(meta=dict(GOOD, resolution=0))
@example(meta=dict(GOOD, resolution=-0.05))
@example(meta=dict(GOOD, resolution=True))
@example(meta=dict(GOOD, origin=[float("inf"), 0.0, 0.0]))
@example(meta=dict(GOOD, image=""))
def test_fuzzed_yaml_fields(meta):
    with tempfile.TemporaryDirectory() as d:
        kind, res = outcome(load_occupancy, write(d, image=room(30), meta=meta))
    r = meta.get("resolution")
    if not (isinstance(r, float) or type(r) is int) or not 0.01 <= r <= 0.5:
        assert kind == "error" and ("'resolution'" in res or "missing field" in res
                                    or "field '" in res), res
    if kind == "ok":
        occ, r, origin = res
        assert occ.shape == (30, 30) and all(math.isfinite(o) for o in origin)


@pytest.mark.fault
@FUZZ
@given(text=st.one_of(st.text(max_size=80), st.binary(max_size=80)))
@example(text=b"\xff\xfe\x00garbage\x80")  # not UTF-8
@example(text="[" * 1100)  # nested past Python's recursion limit
@example(text="#" * 70000)  # far too long for a map YAML
@example(text="")  # empty
@example(text="image: [m.pgm\n")  # not YAML
def test_fuzzed_yaml_text(text):
    with tempfile.TemporaryDirectory() as d:
        kind, res = outcome(load_occupancy, write(d, image=room(30), yaml_text=text))
    assert kind == "error" and "map YAML" in res


# ---- tiny maps and random occupancy: no crash inside the world generator -----------------------
@pytest.mark.fault
@FUZZ
@given(free=st.lists(st.lists(st.booleans(), min_size=1, max_size=10), min_size=1, max_size=10))
@example(free=[[True] * 10] * 10)  # 5 m x 5 m of free space, 100 cells
@example(free=[[False] * 10] * 10)  # no free cell
@example(free=[[True]])  # a 0.5 m map
def test_fuzzed_small_maps(free):
    """Maps of at most 10 x 10 pixels at 0.5 m (one compiled generator: the grid is padded to
    one size) with random free pixels: a world, 'no free start' or 'must span'."""
    w = max(len(r) for r in free)
    img = np.zeros((len(free), w), np.uint8)
    for i, row in enumerate(free):
        img[i, : len(row)] = np.where(row, 254, 0)
    with tempfile.TemporaryDirectory() as d:
        kind, res = outcome(MapWorld, write(d, image=img, meta=dict(GOOD, resolution=0.5)))
    if kind == "ok":
        assert int(res.bank.n_pairs[0]) >= 1
    else:
        assert "no free start" in res or "must span" in res, res
    if not img.any():  # no free pixel
        assert kind == "error"


# ---- start and goal: in a wall, out of reach, outside the map, malformed ------------------------
room_xy = st.floats(0.8, 7.2)  # the 8 m room, beyond the walls' clearance
inside = st.one_of(room_xy, room_xy, st.floats(-0.5, 8.5))  # ... and a little beyond the map
junk = st.sampled_from([float("nan"), float("inf"), -1e30])
malformed = st.one_of(st.lists(st.one_of(inside, junk), max_size=5), st.just("here"),
                      st.tuples(inside, junk), st.tuples(junk, inside, inside), st.just(()))


def split_room(wall, door):
    """An 8 m room split by a 0.2 m wall at pixel column `wall`, with a door (y 3-5 m)."""
    img = room()
    img[:, wall:wall + 2] = 0
    if door:
        img[30:50, wall:wall + 2] = 254
    return img


@pytest.mark.fault
@FUZZ
@given(wall=st.integers(3, 76), door=st.booleans(),
       start=st.tuples(inside, inside, st.floats(-3.2, 3.2)), goal=st.tuples(inside, inside))
@example(wall=40, door=False, start=(1.0, 1.0, 0.0), goal=(6.0, 5.0))  # out of reach
@example(wall=40, door=True, start=(4.05, 1.0, 0.0), goal=(6.0, 5.0))  # start in the wall
@example(wall=40, door=True, start=(1.0, 1.0, 0.0), goal=(1.1, 1.1))  # within goal_radius
@example(wall=40, door=True, start=(1.0, 1.0, 0.0), goal=(6.0, 5.0))  # fine, through the door
def test_fuzzed_start_and_goal(wall, door, start, goal):
    """A start or goal in a wall, in the other half, or outside the map is an error; an
    accepted pair lies on free pixels of one connected free region, exactly where asked."""
    img = split_room(wall, door)
    with tempfile.TemporaryDirectory() as d:
        kind, res = outcome(MapWorld, write(d, image=img), start=start, goal=goal)
    s, g = np.asarray(start[:2]), np.asarray(goal)
    free = img[::-1] > 250  # row 0 at the bottom, as the map frame
    lab, _ = ndimage.label(free)
    inside_map = all(0 <= c < 8.0 for c in (*s, *g))
    cells = [(int(p[1] / 0.1), int(p[0] / 0.1)) for p in (s, g)] if inside_map else []
    if kind == "error":
        assert any(m in res for m in ("not in free space reachable", "lies outside the map",
                                      "within the goal radius")), res
        if not inside_map:
            assert "lies outside the map" in res
        return
    assert inside_map and all(free[c] for c in cells), (start, goal)
    assert lab[cells[0]] == lab[cells[1]], (start, goal)
    pair = np.asarray(res.bank.pairs[0, 0])
    np.testing.assert_allclose(res.to_map(pair[:2]), s, atol=1e-5)
    np.testing.assert_allclose(res.to_map(pair[2:]), g, atol=1e-5)
    assert float(res.bank.heading[0]) == pytest.approx(start[2], abs=1e-6)


@pytest.mark.fault
@FUZZ
@given(start=st.one_of(malformed, st.tuples(inside, inside)),
       goal=st.one_of(malformed, st.tuples(inside, inside), st.none()))
@example(start=[], goal=[])
@example(start="here", goal=(6.0, 5.0))
@example(start=(1.0, float("nan")), goal=(6.0, 5.0))
@example(start=(1.0, 1.0), goal=None)
def test_fuzzed_malformed_start_or_goal(start, goal):
    """Empty, too short or too long, text, NaN or infinite: an error naming the start or goal
    (not a numpy broadcasting error from inside the loader)."""
    if not any(isinstance(p, (str, list)) or (isinstance(p, tuple) and (
            len(p) not in (2,) or not np.isfinite(np.asarray(p, float)).all()))
            for p in (start, goal)) and goal is not None:
        return  # both well-formed: test_fuzzed_start_and_goal's case
    with tempfile.TemporaryDirectory() as d:
        kind, res = outcome(MapWorld, write(d, image=split_room(40, True)), start=start,
                            goal=goal)
    assert kind == "error" and ("start" in res or "goal" in res), res


# ---- the listed cases, each with its message -----------------------------------------------------
@pytest.mark.fault
@pytest.mark.parametrize("case, match", [
    (dict(yaml_text=""), "expected a mapping"),
    (dict(yaml_text="image: m.pgm\n" * 10000), "is not a map_server YAML"),
    (dict(image=b""), "cannot be read"),
    (dict(image=b"P9\n3 3\n255\n" + bytes(9)), "cannot be read"),
    (dict(image=b"P5\n30 20\n255\n" + bytes(100)), "cannot be read"),
    (dict(image=b"P5\n100000 100000\n255\n"), "too large"),
    (dict(image=b"P5\n5000 10\n255\n"), "5000 x 10 pixels; at most 4096"),
    (dict(meta=dict(GOOD, resolution=0)), "field 'resolution' must be a number in"),
    (dict(meta=dict(GOOD, resolution=-0.1)), "field 'resolution' must be a number in"),
    (dict(meta=dict(GOOD, origin=[0, float("nan"), 0])), "field 'origin'"),
    (dict(image=np.zeros((40, 40), np.uint8)), "no free start"),
    (dict(image=np.full((10, 10), 254, np.uint8)), "must span at least 2 m"),
    (dict(start=(4.1, 1.0, 0.0), goal=(6.0, 5.0)), "not in free space reachable"),
    (dict(wall=True, start=(1.0, 1.0, 0.0), goal=(6.0, 5.0)), "not in free space reachable"),
    (dict(start=(1.0, 1.0, 0.0), goal=(50.0, 5.0)), "goal (50.0, 5.0) lies outside the map"),
    (dict(start=(1.0,), goal=(6.0, 5.0)), "the start must be (x, y) or (x, y, yaw)"),
    (dict(start=(1.0, 1.0, 0.0), goal=(1.2, 1.0)), "within the goal radius"),
])
def test_bad_maps_name_the_problem(tmp_path, case, match):
    img = room()
    img[:, 40:42] = 0  # a wall at x = 4.0-4.2 m ...
    if not case.pop("wall", False):
        img[30:50, 40:42] = 254  # ... with a door at y = 3-5 m
    start, goal = case.pop("start", None), case.pop("goal", None)
    case.setdefault("image", img)
    path = write(str(tmp_path), **case)
    with pytest.raises(MapError) as e:
        MapWorld(path, start=start, goal=goal)
    assert match in str(e.value) and "\n" not in str(e.value)


def test_16_bit_images_keep_their_grey_levels(tmp_path):
    """A 16-bit PGM (maxval 65535): mid-grey (unknown) is occupied, white is free; converting
    to 8 bits by clipping would have made every pixel above 255 free."""
    px = np.array([[65535, 32768, 0]], ">u2")
    path = write(str(tmp_path), image=b"P5\n3 1\n65535\n" + px.tobytes())
    occ, _, _ = load_occupancy(path)
    assert occ.tolist() == [[False, True, True]]
