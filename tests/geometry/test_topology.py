"""Border loops of a patch of faces: what tells a ring-shaped strip (a tray's wall) from a band."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from drapecell.core.geometry.topology import boundary_loops


def grid_patch(nx: int, ny: int, hole: tuple[int, int, int, int] | None) -> tuple[np.ndarray, int]:
    """Triangles of an nx × ny grid of unit squares (vertices (nx+1)(ny+1)), less the squares in ``hole``."""
    faces = []
    for i in range(nx):
        for j in range(ny):
            if hole is not None and hole[0] <= i < hole[2] and hole[1] <= j < hole[3]:
                continue
            a, b = i * (ny + 1) + j, (i + 1) * (ny + 1) + j
            faces += [(a, b, b + 1), (a, b + 1, a + 1)]
    return np.array(faces), (nx + 1) * (ny + 1)


@settings(max_examples=30, deadline=None)
@given(nx=st.integers(3, 12), ny=st.integers(3, 12), data=st.data())
def test_a_patch_with_a_hole_has_two_loops_walking_its_borders(nx, ny, data):
    i0 = data.draw(st.integers(1, nx - 2))
    j0 = data.draw(st.integers(1, ny - 2))
    i1 = data.draw(st.integers(i0 + 1, nx - 1))
    j1 = data.draw(st.integers(j0 + 1, ny - 1))
    faces, n = grid_patch(nx, ny, (i0, j0, i1, j1))
    loops = boundary_loops(faces, n)
    assert [len(l) for l in loops] == sorted([2 * (nx + ny), 2 * ((i1 - i0) + (j1 - j0))], reverse=True)
    grid = np.array([(v // (ny + 1), v % (ny + 1)) for v in range(n)])
    for loop in loops:  # each step of a loop is one grid edge, and it closes
        steps = np.abs(np.diff(grid[np.r_[loop, loop[:1]]], axis=0)).sum(axis=1)
        assert (steps == 1).all()
        assert len(set(loop.tolist())) == len(loop)


def test_a_patch_without_a_hole_has_one_loop_and_a_closed_surface_none():
    faces, n = grid_patch(5, 4, None)
    assert [len(l) for l in boundary_loops(faces, n)] == [18]
    tetrahedron = np.array([(0, 2, 1), (0, 1, 3), (1, 2, 3), (0, 3, 2)])
    assert boundary_loops(tetrahedron, 4) == []
