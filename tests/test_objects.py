"""evgrid.objects: connected components of dynamic cells."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from reference import objects_reference
from scipy import ndimage

from evgrid.errors import GeometryError, ParameterError
from evgrid.grid import GridGeometry
from evgrid.objects import find_objects, objects_from_state

GEO = GridGeometry(resolution=0.5, shape=(5, 6), origin=(-1.0, 2.0), frame_id="odom")


def test_components_by_hand():
    occupied = np.zeros((5, 6), bool)
    occupied[0, 0:3] = True          # 3 cells in row 0, cols 0..2
    occupied[3, 4] = occupied[4, 5] = True   # 2 cells touching by a corner
    free = np.zeros((5, 6), bool)
    free[2, 0] = True                # a single cell
    objs = find_objects(occupied, free, GEO, min_cells=1)
    assert [(o.kind, o.cells) for o in objs] == [
        ("recently_occupied", 3), ("recently_occupied", 2), ("recently_free", 1)]
    big = objs[0]
    # centre of cells (0,0..2) is (row 0, col 1): x = -1 + 1.5 * 0.5, y = 2 + 0.5 * 0.5
    assert (big.row, big.col) == (0.0, 1.0)
    assert (big.x, big.y) == (pytest.approx(-0.25), pytest.approx(2.25))
    assert big.area == pytest.approx(3 * 0.25)
    corner = objs[1]
    assert (corner.row, corner.col) == (3.5, 4.5)
    # 4-connectivity splits the corner pair, min_cells drops what is too small
    four = find_objects(occupied, free, GEO, min_cells=1, connectivity=4)
    assert [o.cells for o in four] == [3, 1, 1, 1]
    assert [o.cells for o in find_objects(occupied, free, GEO, min_cells=2)] == [3, 2]


def test_objects_from_detector_state():
    state = np.full((5, 6), -1)
    state[0, :] = 1
    state[1, :] = 0
    dynamic = np.zeros((5, 6), bool)
    dynamic[0, 0:2] = dynamic[1, 3:6] = True
    dynamic[4, 4] = True  # unknown state: neither kind
    objs = objects_from_state(state, dynamic, GEO, min_cells=1)
    assert [(o.kind, o.cells) for o in objs] == [("recently_occupied", 2), ("recently_free", 3)]


def test_bad_input():
    empty = np.zeros((5, 6), bool)
    with pytest.raises(GeometryError, match=r"shape \(4, 6\), the grid has \(5, 6\)"):
        find_objects(np.zeros((4, 6), bool), empty, GEO)
    with pytest.raises(ParameterError, match="min_cells"):
        find_objects(empty, empty, GEO, min_cells=0)
    with pytest.raises(ParameterError, match="connectivity"):
        find_objects(empty, empty, GEO, connectivity=6)


@settings(max_examples=60, deadline=None)
@given(arrays(bool, (7, 9)), st.integers(1, 4))
def test_counts_match_a_plain_labelling(mask, min_cells):
    geo = GridGeometry(0.1, (7, 9))
    objs = find_objects(mask, np.zeros_like(mask), geo, min_cells=min_cells)
    labels, n = ndimage.label(mask, structure=np.ones((3, 3)))
    sizes = sorted((np.bincount(labels.ravel())[1:]).tolist(), reverse=True)
    assert [o.cells for o in objs] == [s for s in sizes if s >= min_cells]
    for o in objs:  # every centroid lies inside the grid
        assert 0 <= o.row <= 6 and 0 <= o.col <= 8


@settings(max_examples=80, deadline=None)
@given(st.integers(1, 60), st.integers(1, 60), st.floats(0.0, 0.6), st.integers(1, 4),
       st.sampled_from([4, 8]), st.integers(0, 2**32 - 1))
def test_equals_whole_grid_labelling_bit_for_bit(h, w, density, min_cells, connectivity, seed):
    """find_objects labels only the flagged cells' bounding box; the objects (centroids to the
    last bit) are those of scipy's labelling and measurements over the whole grid."""
    rng = np.random.default_rng(seed)
    geo = GridGeometry(0.05, (h, w), origin=(-1.3, 2.7))
    occupied = rng.random((h, w)) < density
    free = np.zeros((h, w), bool)
    free[rng.integers(0, h, 5), rng.integers(0, w, 5)] = True  # a few scattered cells
    objs = find_objects(occupied, free, geo, min_cells=min_cells, connectivity=connectivity)
    for kind, mask in (("recently_occupied", occupied), ("recently_free", free)):
        got = [(o.cells, o.x, o.y, o.row, o.col) for o in objs if o.kind == kind]
        assert got == objects_reference(mask, geo, min_cells=min_cells,
                                        connectivity=connectivity)
