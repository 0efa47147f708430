"""ROS map_server maps as worlds, and their one-line errors."""

import numpy as np
import pytest
from PIL import Image

from envs.maps import MapError, MapWorld


def _write_map(tmp_path, img, **meta):
    Image.fromarray(img).save(tmp_path / "m.pgm")
    fields = dict(image="m.pgm", resolution=0.1, origin=[-1.0, -2.0, 0.0], occupied_thresh=0.65,
                  free_thresh=0.196, negate=0)
    fields.update(meta)
    lines = [f"{k}: {v}" for k, v in fields.items() if v is not None]
    (tmp_path / "m.yaml").write_text("\n".join(lines) + "\n")
    return str(tmp_path / "m.yaml")


def _room(n=80):
    img = np.full((n, n), 254, np.uint8)  # free
    img[:2], img[-2:], img[:, :2], img[:, -2:] = 0, 0, 0, 0  # occupied walls
    img[30:50, 38:42] = 0
    img[60:70, 5:15] = 205  # unknown
    return img


def test_loads_a_map_with_start_and_goal(tmp_path):
    path = _write_map(tmp_path, _room())
    m = MapWorld(path, start=(1.0, 4.0, 0.0), goal=(5.5, 1.0))
    assert m.bank.n_worlds == 1 and int(m.bank.n_pairs[0]) == 1
    s = np.asarray(m.bank.pairs[0, 0])
    np.testing.assert_allclose(m.to_map(s[:2]), [1.0, 4.0], atol=1e-5)
    occ = np.asarray(m.bank.occ[0])
    # Image row 0 is the top of the map: the unknown block (rows 60-70) lies near y = 1-2 m.
    ix, iy = int(np.mean([5, 15])) + 1, 80 - 65 + 1
    assert occ[iy, ix] == 1


def test_random_pairs_when_no_start_given(tmp_path):
    m = MapWorld(_write_map(tmp_path, _room()))
    assert int(m.bank.n_pairs[0]) >= 1


def test_missing_file(tmp_path):
    with pytest.raises(MapError, match="not found"):
        MapWorld(str(tmp_path / "nope.yaml"))


def test_bad_field(tmp_path):
    with pytest.raises(MapError, match="'resolution'"):
        MapWorld(_write_map(tmp_path, _room(), resolution=-1))
    with pytest.raises(MapError, match="missing field 'origin'"):
        MapWorld(_write_map(tmp_path, _room(), origin=None))


def test_no_free_start(tmp_path):
    img = np.zeros((40, 40), np.uint8)  # all occupied
    with pytest.raises(MapError, match="no free start"):
        MapWorld(_write_map(tmp_path, img))


def test_unreachable_goal(tmp_path):
    img = _room()
    img[:, 38:42] = 0  # split the room in two
    with pytest.raises(MapError, match="not in free space reachable"):
        MapWorld(_write_map(tmp_path, img), start=(1.0, 1.0, 0.0), goal=(6.0, 5.0))
