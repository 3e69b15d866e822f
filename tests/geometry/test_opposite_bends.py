"""An inside and an outside fillet close together (a joggle: a short drafted wall between a foot
and a rim) are two edges of their own kinds, whether the wall between them is an area or not."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drapecell.core.geometry.construct import filleted_profile, grid_faces, sample_profile
from drapecell.core.geometry.features import extract_features
from drapecell.core.geometry.mesh import Mesh


def joggle(depth: float, draft_deg: float, r_foot: float, r_rim: float, length: float, spacing: float = 0.003) -> Mesh:
    """A floor, a wall ``draft_deg`` off vertical rising ``depth``, and a top, extruded ``length``
    along y; normals up (towards the ply)."""
    run = depth * math.tan(math.radians(draft_deg))
    corners = [(0.0, 0.0), (0.1, 0.0), (0.1 + run, depth), (0.2 + run, depth)]
    segments, _ = filleted_profile(corners, [r_foot, r_rim])
    dz, _ = sample_profile(segments, spacing)
    y = np.linspace(0.0, length, int(round(length / spacing)) + 1)
    v = np.stack([np.repeat(dz[:, 0], len(y)), np.tile(y, len(dz)), np.repeat(dz[:, 1], len(y))], axis=1)
    return Mesh(v, grid_faces(len(dz), len(y)), "joggle")


def straight_wall(depth: float, draft_deg: float, r_foot: float, r_rim: float) -> float:
    """Length of the wall between the two fillets' tangent lines [m]."""
    half_turn = math.radians(90.0 - draft_deg) / 2
    return depth / math.cos(math.radians(draft_deg)) - (r_foot + r_rim) * math.tan(half_turn)


@pytest.mark.parametrize(
    "depth, length",
    [
        (0.031, 0.3),  # the wall (9 mm) is narrower than an area may be, but large enough for one
        (0.026, 0.15),  # the wall (4 mm × 150 mm) is neither wide nor large enough for an area
    ],
)
def test_an_inside_and_an_outside_fillet_beside_a_short_wall_are_two_edges(depth, length):
    r_foot, r_rim, draft = 0.012, 0.015, 10.0
    assert 0.0 < straight_wall(depth, draft, r_foot, r_rim) < 0.012
    feats = extract_features(joggle(depth, draft, r_foot, r_rim, length))
    kinds = sorted((e.kind, e) for e in feats.edges)
    assert [k for k, _ in kinds] == ["inside", "outside"]
    bend = 90.0 - draft
    for kind, e in kinds:
        want = r_foot if kind == "inside" else r_rim
        assert abs(e.radius_m - want) <= 0.15 * want, (kind, e.radius_m)
        # the strips the side bend is read on reach across a wall this short into the other fillet
        assert abs(math.degrees(e.bend_angle_rad) - bend) <= 10.0, (kind, math.degrees(e.bend_angle_rad))
        y = np.concatenate([p[:, 1] for p in e.polylines])
        assert np.ptp(y) >= 0.9 * length
