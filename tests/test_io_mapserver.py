"""evgrid.io.mapserver: map_server PGM + YAML, read and write."""

from __future__ import annotations

import numpy as np
import pytest

from evgrid.errors import InputFormatError, ParameterError
from evgrid.grid import GridGeometry
from evgrid.io import read_map, write_map


def _pgm(path, pixels):
    pixels = np.asarray(pixels, dtype=np.uint8)
    h, w = pixels.shape
    path.write_bytes(f"P5\n{w} {h}\n255\n".encode() + pixels.tobytes())


def _yaml(path, **fields):
    base = {"image": "m.pgm", "resolution": 0.1, "origin": "[-1.0, 2.0, 0.0]",
            "occupied_thresh": 0.65, "free_thresh": 0.196, "negate": 0}
    base.update(fields)
    path.write_text("".join(f"{k}: {v}\n" for k, v in base.items()))
    return path


def test_trinary_reading_by_hand(tmp_path):
    # p = (255 - v) / 255: v=0 -> 1.0 occupied, v=254 -> 0.004 free, v=205 -> 0.196 unknown
    # (not < 0.196), v=100 -> 0.61 unknown, v=80 -> 0.686 occupied
    _pgm(tmp_path / "m.pgm", [[0, 254, 205], [100, 80, 255]])
    geo, data = read_map(_yaml(tmp_path / "m.yaml"))
    assert geo.shape == (2, 3) and geo.resolution == 0.1 and geo.origin == (-1.0, 2.0)
    # image row 0 is the top of the map: it becomes grid row 1
    np.testing.assert_array_equal(data, [[-1, 100, 0], [100, 0, -1]])


def test_negate_and_scale_modes(tmp_path):
    _pgm(tmp_path / "m.pgm", [[0, 255, 128]])
    _, negated = read_map(_yaml(tmp_path / "m.yaml", negate=1))
    np.testing.assert_array_equal(negated, [[0, 100, -1]])  # p = v / 255: 0.502 is unknown
    _, scaled = read_map(_yaml(tmp_path / "m.yaml", mode="scale"))
    # v=128: p = 127/255 = 0.498; 1 + 98 * (0.498 - 0.196) / (0.65 - 0.196) = 66.2 -> 66
    np.testing.assert_array_equal(scaled, [[100, 0, 66]])
    _, raw = read_map(_yaml(tmp_path / "m.yaml", mode="raw"))
    np.testing.assert_array_equal(raw, [[0, 255, 128]])


def test_write_then_read_round_trips(tmp_path):
    geo = GridGeometry(0.05, (3, 4), (12.5, -3.25), "map")
    data = np.array([[-1, 0, 100, 0], [100, 100, -1, 0], [0, 0, 0, -1]], dtype=np.int8)
    yaml_path = write_map(tmp_path / "room.yaml", data, geo)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["room.pgm", "room.yaml"]
    back_geo, back = read_map(yaml_path)
    np.testing.assert_array_equal(back, data)
    assert back_geo.origin == geo.origin and back_geo.resolution == geo.resolution
    # map_saver's pixel values: free 254, occupied 0, unknown 205
    raw = (tmp_path / "room.pgm").read_bytes()[-12:]
    assert set(raw) == {0, 205, 254}


def test_bad_maps_are_one_line_errors(tmp_path):
    _pgm(tmp_path / "m.pgm", [[0]])
    with pytest.raises(InputFormatError, match="does not exist"):
        read_map(tmp_path / "none.yaml")
    (tmp_path / "bad.yaml").write_text("image: m.pgm\nresolution: 0.1\n")
    with pytest.raises(InputFormatError, match="lacks origin, occupied_thresh, free_thresh"):
        read_map(tmp_path / "bad.yaml")
    with pytest.raises(InputFormatError, match="yaw 0.5 is not supported"):
        read_map(_yaml(tmp_path / "m.yaml", origin="[0, 0, 0.5]"))
    with pytest.raises(InputFormatError, match="cannot read map image"):
        read_map(_yaml(tmp_path / "m.yaml", image="missing.pgm"))
    with pytest.raises(ParameterError, match="-1 or 0..100"):
        write_map(tmp_path / "w.yaml", np.array([[101]]), GridGeometry(1.0, (1, 1)))


def test_real_map_yaml_comments_quotes_block_lists(tmp_path):
    # The shapes of map files found in the wild: a comment line, a quoted image name with a
    # trailing comment, a block list for the origin, and an unknown key map_server ignores.
    _pgm(tmp_path / "m.pgm", [[0, 254, 205], [100, 80, 255]])
    _yaml(tmp_path / "m.yaml")
    (tmp_path / "real.yaml").write_text(
        "# saved by map_saver\n"
        "image: 'm.pgm'  # relative to this file\n"
        "resolution: 0.050000\n"
        "origin:\n  - -1.0\n  - 2.5\n  - 0.0\n"
        'mode: "trinary"\n'
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
        "setting_from_another_tool: {a: 1}\n"
    )
    geo, data = read_map(tmp_path / "real.yaml")
    assert geo.resolution == 0.05
    np.testing.assert_allclose(geo.origin, (-1.0, 2.5))
    assert data.shape == read_map(tmp_path / "m.yaml")[1].shape


def test_invalid_yaml_is_a_one_line_error(tmp_path):
    (tmp_path / "bad.yaml").write_text("image: [m.pgm\nresolution: 0.1\n")
    with pytest.raises(InputFormatError, match=r"bad.yaml line \d+: not valid YAML"):
        read_map(tmp_path / "bad.yaml")
    (tmp_path / "list.yaml").write_text("- image\n- resolution\n")
    with pytest.raises(InputFormatError, match="expected a mapping"):
        read_map(tmp_path / "list.yaml")
