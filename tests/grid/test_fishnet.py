"""Kinematic draping against cases with known answers: a flat mould (no shear, an exact
rotation of the ply), a cylinder (developable: no shear, fibres keep their length along the
arc), a sphere (the shear its Gaussian curvature implies; KinDrape's hemisphere figure)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drapecell.core.draping.fishnet import drape, net_for_outline
from drapecell.core.draping.surface import MeshSurface
from drapecell.core.geometry.construct import grid_faces
from drapecell.core.geometry.mesh import Mesh


def sheet(fn, u: np.ndarray, v: np.ndarray) -> Mesh:
    gu, gv = np.meshgrid(u, v, indexing="ij")
    return Mesh(fn(gu.ravel(), gv.ravel()), grid_faces(len(u), len(v)))


def hemisphere(radius: float = 1.0, n: int = 250) -> Mesh:
    theta = np.linspace(0, math.pi / 2, n)[1:]
    phi = np.linspace(0, 2 * math.pi, 4 * n, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    v = np.vstack([[0, 0, radius], radius * np.c_[(np.sin(t) * np.cos(p)).ravel(), (np.sin(t) * np.sin(p)).ravel(), np.cos(t).ravel()]])
    m = len(phi)
    faces = [[0, 1 + k, 1 + (k + 1) % m] for k in range(m)]
    for r in range(len(theta) - 1):
        for k in range(m):
            a, b = 1 + r * m + k, 1 + r * m + (k + 1) % m
            faces += [[a, a + m, b], [b, a + m, b + m]]
    return Mesh(v, np.array(faces))


@pytest.mark.parametrize("angle_deg", [0.0, 30.0, 45.0])
def test_flat_mould_no_shear_and_the_ply_lands_rotated_exactly(angle_deg):
    surface = MeshSurface(sheet(lambda x, y: np.c_[x, y, np.zeros_like(x)], np.linspace(-0.5, 0.5, 21), np.linspace(-0.3, 0.3, 13)))
    outline = np.array([[-0.3, -0.1], [0.3, -0.1], [0.3, 0.1], [-0.3, 0.1]])
    net = net_for_outline(surface, outline, np.zeros(2), np.zeros(3), np.array([1.0, 0, 0]), math.radians(angle_deg), 0.01)
    assert np.nanmax(np.abs(net.cell_shear())) < 2e-5  # open3d answers in float32
    uv = np.random.default_rng(0).uniform([-0.3, -0.1], [0.3, 0.1], (50, 2))
    assert np.allclose(net.map(uv), np.c_[uv, np.zeros(50)], atol=1e-6)  # the ply plane is the mould


@pytest.mark.parametrize("angle_deg", [0.0, 45.0])
def test_cylinder_is_developable_no_shear_and_arc_lengths_kept(angle_deg):
    radius = 0.5

    def cylinder(x, s):  # axis along x, s = arc length round it
        return np.c_[x, radius * np.sin(s / radius), radius * np.cos(s / radius)]

    surface = MeshSurface(sheet(cylinder, np.linspace(-0.4, 0.4, 81), np.linspace(-0.6, 0.6, 241)))
    outline = np.array([[-0.25, -0.2], [0.25, -0.2], [0.25, 0.2], [-0.25, 0.2]])
    net = net_for_outline(surface, outline, np.zeros(2), np.array([0, 0, radius]), np.array([1.0, 0, 0]), math.radians(angle_deg), 0.01)
    assert np.nanmax(np.abs(np.degrees(net.cell_shear()))) < 0.3  # a faceted cylinder (5 mm facets)
    # a ply point (u, v) lands at arc length v round the cylinder, u along its axis
    uv = np.array([[0.2, 0.15], [-0.1, -0.18], [0.0, 0.1]])
    expected = cylinder(uv[:, 0], uv[:, 1])
    assert np.allclose(net.map(uv, surface), expected, atol=1.5e-3)


def test_sphere_shear_is_the_integrated_gaussian_curvature_near_the_start():
    surface = MeshSurface(hemisphere())
    d = 0.075
    net = drape(surface, np.array([0, 0, 1.0]), np.array([1.0, 0, 0]), 0.0, d, (-12, 12), (-12, 12))
    shear = net.cell_shear()
    i0 = net.i0
    # with geodesic generators the shear of a cell is ∫K dA over the net rectangle from the start
    # to its centre: K = 1 on a unit sphere, the rectangle is about (a − ½)(b − ½) d²
    for a, b in [(1, 1), (2, 2), (3, 1), (4, 2), (-3, 2), (2, -4)]:
        ia = i0 + a - 1 if a > 0 else i0 + a
        jb = i0 + b - 1 if b > 0 else i0 + b
        predicted = (abs(a) - 0.5) * (abs(b) - 0.5) * d * d * np.sign(a * b)
        assert shear[ia, jb] == pytest.approx(predicted, rel=0.03), (a, b)
    # KinDrape (FIELD_NOTES): a 24 × 24 net, d = 0.075, unit hemisphere from the pole: about 38°
    worst = math.degrees(np.nanmax(np.abs(shear)))
    assert 34.0 < worst < 42.0, worst
    assert net.residual_m < 1e-6  # every fibre segment keeps its length d


def test_edge_panel_nets_cover_the_ply_with_low_shear():
    from drapecell.core.geometry.examples import MOULDS

    surface = MeshSurface(MOULDS["edge_panel"](0.006).mesh)
    outline = np.array([[-0.6, -0.175], [0.6, -0.175], [0.6, 0.175], [-0.6, 0.175]])
    for angle in (0.0, 45.0):
        net = net_for_outline(surface, outline, np.zeros(2), np.zeros(3), np.array([1.0, 0, 0]), math.radians(angle), 0.01)
        corners = net.map(outline)
        assert np.all(np.abs(corners[:, 0]) < 0.6) and np.all(np.abs(corners[:, 1]) <= 0.175 + 1e-6)
        assert math.degrees(np.nanmax(np.abs(net.shear_at(outline * 0.99)))) < 5.0
