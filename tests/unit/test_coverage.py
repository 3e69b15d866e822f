"""Coverage of a feature shared by two faces, and the run record's picture of who pressed what."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from drapecell.core.contact.coverage import COVERAGE_RADIUS_M, FeatureSamples, coverage, first_pressed_by
from drapecell.core.geometry.mesh import Mesh
from drapecell.plugins.drape_recorder import triangle_faces


def strip_mesh(n: int) -> Mesh:
    """n unit squares in a row along x (2n triangles), 10 mm a side."""
    x = np.arange(n + 1) * 0.01
    v = np.r_[np.c_[x, np.zeros(n + 1), np.zeros(n + 1)], np.c_[x, np.full(n + 1, 0.01), np.zeros(n + 1)]]
    faces = [(i, i + 1, n + 2 + i) for i in range(n)] + [(i, n + 2 + i, n + 1 + i) for i in range(n)]
    return Mesh(v, np.array(faces), "strip")


@settings(max_examples=40, deadline=None)
@given(n=st.integers(4, 30), data=st.data())
def test_each_sample_is_pressed_by_the_first_face_that_reached_it(n, data):
    mesh = strip_mesh(n)
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    samples = FeatureSamples("area-0", centroids, np.full(len(centroids), 1e-4))
    order = np.argsort(centroids[:, 0], kind="stable")
    a = data.draw(st.integers(0, len(order)))
    b = data.draw(st.integers(a, len(order)))
    # the stamp touched the first a samples, the roller those from a // 2 to b (overlapping the stamp's)
    touched = {"stamp": centroids[order[:a]], "roller": centroids[order[a // 2 : b]]}
    names, by = first_pressed_by(samples, touched)
    assert names == tuple(k for k, v in touched.items() if len(v))
    expected = np.full(len(centroids), -1)
    expected[order[a // 2 : b]] = names.index("roller") if "roller" in names else -1
    expected[order[:a]] = names.index("stamp") if "stamp" in names else -1
    assert np.array_equal(by, expected)
    both = coverage(samples, np.vstack([touched["stamp"], touched["roller"]]))
    assert np.array_equal(both.covered, by >= 0)


def test_the_picture_colours_a_shared_area_by_the_face_that_pressed_each_part():
    mesh = strip_mesh(10)
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    samples = FeatureSamples("area-0", centroids, np.full(len(centroids), 1e-4))
    left = centroids[:, 0] < 0.05
    cov = coverage(samples, centroids[left | (centroids[:, 0] > 0.08)])
    cov.faces, cov.pressed_by = first_pressed_by(samples, {"c.stamp": centroids[left], "c.roller": centroids[centroids[:, 0] > 0.08]})
    names, by_face, covered = triangle_faces(mesh, {"area-0": cov}, {"area-0": "c.stamp + c.roller"})
    assert names == ["c.roller", "c.stamp"]
    assert np.all(by_face[left] == names.index("c.stamp"))
    assert np.all(by_face[centroids[:, 0] > 0.08] == names.index("c.roller"))
    middle = ~left & (centroids[:, 0] <= 0.08)  # missed: the feature's first assigned face, and red
    assert np.all(by_face[middle] == names.index("c.stamp")) and np.all(covered[middle] == 0)
    assert np.all(covered[~middle] == 1)
    assert COVERAGE_RADIUS_M < 0.003  # the strip's samples are 3.3 mm apart or more: one does not cover its neighbour
