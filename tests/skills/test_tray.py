"""The tray (a female mould): strokes down its wall all round, and roller passes over the floor's
border band the combined tool's stamp cannot press (its other faces would hit the walls)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drapecell.core.contact.strokes import Workspace

pytestmark = pytest.mark.slow  # plans the whole tray: `pytest -m slow`

TRAY_POSE = "{position: [-0.62, 0.0, -0.3], rpy_deg: [0, 0, 90]}"  # as in examples/recipes/tray_auto_drape.yaml


@pytest.fixture(scope="module")
def tray(tmp_path_factory):
    from helpers import context

    _, _, ctx = context(tmp_path_factory.mktemp("tray"), "tray", "combined", pose=TRAY_POSE)
    return ctx, Workspace.of(ctx, "test")


def test_squeegee_strokes_run_down_the_tray_wall_from_its_top_to_its_foot_all_round(tray):
    from drapecell.skills.squeegee import is_ring, ring_lines

    ctx, ws = tray
    wall = ws.feature("area-2", "test")
    loops = is_ring(ws, wall)
    assert loops is not None and len(loops) == 2
    vertices = ctx.mould.mesh.vertices
    top, foot = sorted((vertices[l] for l in loops), key=lambda p: -p[:, 2].mean())
    width, overlap = 0.03, 0.25
    lines = ring_lines(ws, wall, loops, width, overlap, "test")
    perimeter = np.linalg.norm(np.diff(np.vstack([top, top[:1]]), axis=0), axis=1).sum()
    assert len(lines) == math.ceil(perimeter / (width * (1 - overlap)) - 1e-9)
    starts = np.array([p[0] for p, _ in lines])
    for (points, normals), start in zip(lines, starts):
        d, _, _ = ws.mould.query(points)
        assert np.abs(d).max() < 1e-4  # on the surface
        assert np.linalg.norm(top - start, axis=1).min() < 0.0075  # 5 mm above the wall's top (its vertices 4 mm apart)
        assert np.linalg.norm(foot - points[-1], axis=1).min() < 0.004  # down to its foot (the fillet's start)
        assert points[-1][2] < points[0][2] - 0.045  # down the wall, not along it
        assert np.all(np.linalg.norm(normals, axis=1) > 0.99)
    # side by side round the top edge: no gap wider than the pitch between neighbours
    ordered = starts[np.argsort(np.arctan2(starts[:, 1] - starts[:, 1].mean(), starts[:, 0] - starts[:, 0].mean()))]
    gaps = np.linalg.norm(np.diff(np.vstack([ordered, ordered[:1]]), axis=0), axis=1)
    assert gaps.max() <= width * (1 - overlap) + 0.003


def test_floor_passes_follow_the_wall_at_the_pitch_and_reach_every_missed_point(tray):
    from drapecell.core.contact.stamp_tiles import plane_raster
    from drapecell.skills.roller import AREA_PASS_INSET_M, area_lines

    ctx, ws = tray
    floor = ws.feature("area-1", "test")
    mesh = ctx.mould.mesh
    axes = np.asarray(floor.axes)
    raster = plane_raster(mesh.vertices, mesh.faces, np.asarray(floor.faces), floor.centroid, axes, floor.normal, reach=0.05)
    points = ws.samples(floor).points
    to_wall = raster.lookup(raster.to_blocked, (points - floor.centroid) @ axes.T, np.inf)
    missed = points[to_wall < 0.045]  # the border band, 45 mm wide
    width, overlap = 0.025, 0.2
    lines = area_lines(ws, floor, missed, width, overlap)
    assert lines
    levels = [width / 2 - AREA_PASS_INSET_M + k * width * (1 - overlap) for k in range(3)]
    for line, _ in lines:
        d = raster.lookup(raster.to_blocked, (line - floor.centroid) @ axes.T, np.nan)
        assert np.isfinite(d).all()
        assert min(abs(np.median(d) - level) for level in levels) < 0.003  # on one of the pass levels
        assert np.abs((line - floor.centroid) @ floor.normal).max() < 1e-9  # in the floor's plane
        step = np.diff(line, axis=0)
        heading = np.unwrap(np.arctan2(step @ axes[1], step @ axes[0]))
        # no tight turn for the wrist to spin round (an inner contour's corner is cut and run on straight)
        assert np.abs(np.diff(heading)).max() < 0.35
    every = np.vstack([line for line, _ in lines])
    reach = np.linalg.norm(missed[:, None, :] - every[None, ::3, :], axis=2).min(axis=1)
    assert reach.max() <= width / 2  # every missed point lies under some pass's width


def test_roller_passes_roll_across_a_floor_corner_the_stamp_left_and_press_all_of_it(tray):
    """The floor's corner beside the walls (the stamp's other faces would hit them there): the
    roller rolls (its axis across each pass), presses every missed sample, its whole tool clear."""
    from drapecell.core.contact.coverage import FeatureSamples, coverage
    from drapecell.core.motion.surface_path import CONTACT
    from drapecell.core.contact.strokes import make_face, planned_touch
    from drapecell.skills.roller import RollerParams, plan_area_passes

    ctx, ws = tray
    floor = ws.feature("area-1", "test")
    points = ws.samples(floor).points
    corner = points[np.argmax(points[:, 0] + points[:, 1])]  # the corner farthest along +x +y
    missed = points[np.linalg.norm(points - corner, axis=1) < 0.03]
    tool = ctx.tools["combined"]
    face = make_face(ctx, tool, tool.face("roller"))
    failed: list[str] = []
    strokes = plan_area_passes(ws, face, floor, missed, RollerParams(feature="area-1"), ctx.q_start, "test", failed)
    assert strokes and not failed
    for stroke in strokes:
        contact = stroke.face_poses[stroke.path.kind == CONTACT]
        travel = np.gradient(contact[:, :3, 3], axis=0)
        travel /= np.linalg.norm(travel, axis=1, keepdims=True)
        # the roller's axis across the pass: it rolls (the direction of travel is less sure at the ends)
        assert np.abs(np.einsum("ij,ij->i", contact[2:-2, :3, 1], travel[2:-2])).max() < 0.05
        assert stroke.clearance_m >= 0.0 and 10.0 <= stroke.planned_force_n.max() <= 60.0
    pressed = coverage(FeatureSamples("corner", missed, np.ones(len(missed))), planned_touch(ws, strokes))
    assert pressed.fraction == 1.0
