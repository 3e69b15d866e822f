"""Contact skills' geometry against the feature, without a cell: stroke stations, roller passes,
stamp roll-off, the contact force model and the tool body check."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from drapecell.core.contact.collision import CLEARANCE_EXACT_M, MouldDistance, body_clearance, face_geometry, stamp_face, tool_geometry
from drapecell.core.contact.force import area_stiffness, depth_for_force, face_contact
from drapecell.core.geometry.mesh import Mesh
from drapecell.core.limits import PRESSING_TOLERANCE_M
from drapecell.plugins.tools import combined, roller, squeegee, stamp
from drapecell.skills.roller import pass_angles
from drapecell.skills.squeegee import stations
from drapecell.skills.stamp import rolloff_poses


def plane(half: float = 0.2, n: int = 41) -> Mesh:
    x = np.linspace(-half, half, n)
    X, Y = np.meshgrid(x, x, indexing="ij")
    v = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return Mesh(v, np.r_[np.c_[a, b, c], np.c_[a, c, d]], "plane")


def down(p) -> np.ndarray:
    """A TCP pose at ``p`` with z pointing down into the plane z = 0."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = p
    return T


@settings(max_examples=40, deadline=None)
@given(length=st.floats(0.05, 2.0), width=st.floats(0.01, 0.08), overlap=st.floats(0.0, 0.8))
def test_stations_cover_the_line_with_the_overlap_middle_first(length, width, overlap):
    s = stations(length, width, overlap)
    ordered = np.sort(s)
    if length > width:
        assert ordered[0] == pytest.approx(width / 2) and ordered[-1] == pytest.approx(length - width / 2)
        gaps = np.diff(ordered)
        assert np.all(gaps <= width * (1 - overlap) + 1e-9)  # neighbours overlap by at least the share asked
    else:
        assert s.tolist() == [pytest.approx(length / 2)]
    assert abs(s[0] - length / 2) <= abs(s[-1] - length / 2) + 1e-12  # from the middle outwards


def test_closed_line_stations_go_round_once():
    s = stations(1.0, 0.04, 0.25, closed=True)
    assert len(s) == math.ceil(1.0 / 0.03) and np.allclose(np.diff(np.sort(s)), 1.0 / len(s))


def test_roller_passes_press_the_whole_fillet_arc():
    tol = 5e-4
    for R, bend in ((0.0104, math.radians(60)), (0.0154, math.radians(77)), (0.03, math.radians(90))):
        angles = pass_angles(R, 0.008, bend, 0.2, tol)
        half_cover = math.acos(1 - tol / (R - 0.008))
        grid = np.linspace(-bend / 2, bend / 2, 400)
        covered = np.min(np.abs(grid[:, None] - angles[None]), axis=1) <= half_cover + 1e-9
        assert covered.all()
        assert abs(angles[0]) == min(abs(angles))  # the fillet's middle first
    assert len(pass_angles(0.0081, 0.008, math.radians(60), 0.2, tol)) == 1  # a snug roller: one pass


def test_roller_refuses_a_fillet_smaller_than_its_radius():
    from types import SimpleNamespace

    from drapecell.core.errors import PlanningError
    from drapecell.core.geometry.features import EdgeFeature
    from drapecell.skills.roller import RollerParams, plan_feature

    edge = EdgeFeature(
        "edge-7", "inside", [np.zeros((2, 3))], 0.1, math.radians(90), 0.005, 0.005, 0.001, math.inf, np.zeros(0, int), np.zeros(0, int)
    )
    face = SimpleNamespace(spec=roller())
    with pytest.raises(PlanningError, match=r"edge-7 has radius 5.0 mm, smaller than the roller's 8.0 mm"):
        plan_feature(None, face, edge, RollerParams(feature="edge-7"), np.zeros(6))


@pytest.mark.parametrize("tool", [squeegee(), roller(), stamp()], ids=lambda t: t.name)
def test_force_grows_with_depth_and_depth_for_force_inverts_it(tool):
    mould = MouldDistance(plane())
    g, k = face_geometry(tool), area_stiffness(tool)
    forces = [face_contact(g, down([0, 0, -d])[None], mould, k).force_n[0] for d in (0.0, 2e-4, 5e-4, 1e-3)]
    assert forces[0] == 0.0 and np.all(np.diff(forces) > 0)
    d = depth_for_force(g, down([0, 0, 0]), np.array([0, 0, -1.0]), mould, k, 30.0)
    assert face_contact(g, down([0, 0, -d])[None], mould, k).force_n[0] == pytest.approx(30.0, rel=0.01)


def test_stamp_force_on_a_plane_matches_the_winkler_integral():
    tool = stamp()
    mould, g, k = MouldDistance(plane()), face_geometry(stamp()), area_stiffness(stamp())
    d = 5e-4
    R, W = tool.rolloff_radius_m, tool.width_m
    # the face's gap at arc x is about x² / 2R: pressed strip half-width a = sqrt(2 R d)
    a = math.sqrt(2 * R * d)
    expected = k * W * (2 * d * a - 2 * a**3 / (6 * R))
    got = face_contact(g, down([0, 0, -d])[None], mould, k).force_n[0]
    assert got == pytest.approx(expected, rel=0.05)


def test_stamp_rolloff_touches_each_line_point_with_the_face_arc_and_rolls_by_length_over_radius():
    spec = stamp()
    u = np.linspace(-0.045, 0.045, 46)
    points = np.c_[u, np.zeros_like(u), np.zeros_like(u)]
    normals = np.tile([0.0, 0.0, 1.0], (len(u), 1))
    T_axis = rolloff_poses(spec, points, normals, depth=0.0)
    T_face = T_axis.copy()
    T_face[:, :3, 3] += T_axis[:, :3, 2] * spec.rolloff_radius_m  # back from the roll axis to the face centre
    for k in (0, 23, 45):
        F, m = stamp_face(spec, np.array([u[k]]))
        assert np.allclose(T_face[k, :3, :3] @ F[0] + T_face[k, :3, 3], points[k], atol=1e-9)
        assert np.allclose(T_face[k, :3, :3] @ m[0], -normals[k], atol=1e-9)
    tilt = [math.atan2(T[0, 2], -T[2, 2]) for T in T_face[[0, -1]]]
    assert abs(tilt[0] - tilt[1]) == pytest.approx(0.09 / spec.rolloff_radius_m, rel=1e-6)  # roll-off angle
    # the roll axis moves straight, the length of the line: rolling without slipping
    assert np.allclose(T_axis[:, 2, 3], spec.rolloff_radius_m) and T_axis[-1, 0, 3] - T_axis[0, 0, 3] == pytest.approx(0.09)


@pytest.mark.parametrize("kind", ["squeegee", "roller", "stamp"])
def test_each_combined_face_presses_a_flat_surface_with_the_other_faces_clear(kind):
    mould = MouldDistance(plane())
    tool = combined()
    face = tool.face(kind)
    geometry = tool_geometry(tool, face)
    # the other faces are in the body, placed by their own flange poses
    assert len(geometry.body) > len(face_geometry(face).body)
    assert body_clearance(geometry, down([0, 0, -3e-4])[None], mould).ok
    own = len(face_geometry(face).points)
    others = geometry.points[own:] @ down([0, 0, -3e-4])[:3, :3].T + down([0, 0, -3e-4])[:3, 3]
    assert others[:, 2].min() > 0.02  # the other faces stand well above the surface
    # tipping the head 60° about the flange y axis turns a neighbouring face down; lowered onto the
    # surface, the check finds that face in it
    turn = np.eye(4)
    turn[:3, :3] = np.array([[0.5, 0, math.sqrt(3) / 2], [0, 1, 0], [-math.sqrt(3) / 2, 0, 0.5]])
    for t in (turn, np.linalg.inv(turn)):
        tipped = down([0, 0, 0.0]) @ np.linalg.inv(face.tcp_from_flange) @ t @ face.tcp_from_flange
        c = body_clearance(geometry, tipped[None], mould)
        if c.min_distance_m < 0.05:  # this turn brought a face down (the other turns it up)
            for _ in range(10):  # far from the mould the figure is a lower bound: lower until inside
                tipped[2, 3] -= c.min_distance_m + 0.001
                c = body_clearance(geometry, tipped[None], mould)
                if not c.ok:
                    break
            assert not c.ok and c.min_distance_m > -0.0011
            break
    else:
        pytest.fail("no turn of the head brought another face down")


def test_a_point_beyond_the_rim_is_outside_and_one_under_the_sheet_is_inside():
    mould = MouldDistance(plane(half=0.1, n=11))
    d, _, _ = mould.query(np.array([[0.13, 0.0, -0.02], [0.05, 0.0, -0.02], [0.0, 0.0, 0.01]]))
    assert d[0] == pytest.approx(math.hypot(0.03, 0.02), abs=1e-6)  # beside the rim, below its level: outside
    assert d[1] == pytest.approx(-0.02, abs=1e-6) and d[2] == pytest.approx(0.01, abs=1e-6)


def wave_sheet() -> MouldDistance:
    """A small curved open sheet (its rim within reach of the poses below)."""
    x = np.linspace(-0.1, 0.1, 21)
    X, Y = np.meshgrid(x, x, indexing="ij")
    v = np.c_[X.ravel(), Y.ravel(), 0.02 * np.cos(12 * X.ravel())]
    idx = np.arange(x.size**2).reshape(x.size, x.size)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return MouldDistance(Mesh(v, np.r_[np.c_[a, b, c], np.c_[a, c, d]], "wave"))


def random_poses(seed: int, count: int = 150, z_range=(-0.01, 0.06)) -> list[np.ndarray]:
    """TCP poses pointing roughly down at the sheet, on it, above it, and past its rim."""
    rng = np.random.default_rng(seed)
    poses = []
    for _ in range(count):
        z = np.array([0.0, 0.0, -1.0]) + rng.normal(scale=0.6, size=3)
        z /= np.linalg.norm(z)
        xa = np.cross(rng.normal(size=3), z)
        xa /= np.linalg.norm(xa)
        T = np.eye(4)
        T[:3, :3] = np.c_[xa, np.cross(z, xa), z]
        T[:3, 3] = [rng.uniform(-0.15, 0.15), rng.uniform(-0.15, 0.15), rng.uniform(*z_range)]
        poses.append(T)
    return poses


def test_the_culled_body_check_agrees_with_checking_every_body_point():
    """Random tool poses on and around a small curved sheet: the same verdict as the exhaustive
    check, the exact figure wherever the body comes close, a lower bound elsewhere; asked for the
    verdict only, the same verdict."""
    mould = wave_sheet()
    tool = combined()
    geometry = tool_geometry(tool, tool.face("squeegee"))
    poses = random_poses(3)
    body = geometry.body
    for T in poses:
        exhaustive = mould.query(body @ T[:3, :3].T + T[:3, 3])[0].min()
        culled = body_clearance(geometry, T[None], mould).min_distance_m
        assert (culled < 0) == (exhaustive < 0)
        assert culled <= exhaustive + 1e-9
        if culled < CLEARANCE_EXACT_M:
            assert culled == pytest.approx(exhaustive, abs=1e-9)
        assert body_clearance(geometry, T[None], mould, exact_m=0.0).ok == (exhaustive >= 0)
    all_at_once = body_clearance(geometry, np.array(poses), mould)
    assert all_at_once.min_distance_m == pytest.approx(min(mould.query(body @ T[:3, :3].T + T[:3, 3])[0].min() for T in poses), abs=1e-9)


def flat_plate(half: float = 0.1) -> MouldDistance:
    """A flat open square sheet at z = 0 (a plate with its outer rim)."""
    x = np.linspace(-half, half, 11)
    X, Y = np.meshgrid(x, x, indexing="ij")
    v = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    idx = np.arange(x.size**2).reshape(x.size, x.size)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return MouldDistance(Mesh(v, np.r_[np.c_[a, b, c], np.c_[a, c, d]], "plate"))


_PLATE = flat_plate()
_WHOLE_TOOL = {}


@settings(max_examples=60, deadline=None)
@given(
    kind=st.sampled_from(["squeegee", "roller", "stamp"]),
    beyond=st.floats(-0.03, 0.12),
    height=st.floats(-0.06, 0.06),
    along=st.floats(-0.12, 0.12),
    tilt=st.floats(-1.2, 1.2),
    yaw=st.floats(-math.pi, math.pi),
)
def test_the_verdict_beside_and_under_a_plates_rim_is_every_samples(kind, beyond, height, along, tilt, yaw):
    """The verdict-only check counts a cluster or part nearest the rim only when its sphere reaches
    under the rim face's plane: beside, above and under a plate's edge, whether the whole tool
    touches is what looking at every one of its samples says."""
    from drapecell.core.contact.collision import ToolGeometry

    if kind not in _WHOLE_TOOL:
        g = tool_geometry(combined(), combined().face(kind))
        _WHOLE_TOOL[kind] = ToolGeometry(g.name, g.points, g.area, np.zeros(len(g.points), bool))
    whole = _WHOLE_TOOL[kind]
    c, s, ct, st_ = math.cos(yaw), math.sin(yaw), math.cos(tilt), math.sin(tilt)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.array([[1.0, 0.0, 0.0], [0.0, ct, -st_], [0.0, st_, ct]])
    T = np.eye(4)
    T[:3, :3] = R @ np.diag([1.0, -1.0, -1.0])  # z down at the plate, tilted and turned
    T[:3, 3] = [0.1 + beyond, along, height]
    exhaustive = _PLATE.query(whole.points @ T[:3, :3].T + T[:3, 3])[0].min()
    assert body_clearance(whole, T[None], _PLATE, exact_m=0.0).ok == (exhaustive >= 0.0)


@settings(max_examples=60, deadline=None)
@given(depth=st.floats(-0.03, 0.03), reach=st.floats(-0.01, 0.018))
def test_a_body_line_beside_a_plates_rim_is_inside_where_every_sample_says(depth, reach):
    """A body of one cluster (a line of samples, 18 mm long) beside a plate's edge, above or below
    its level, poking under the plate by up to 18 mm: its sphere can be clear of the sheet with
    its centre beyond the rim while samples lie under the plate; the verdict is every sample's."""
    from drapecell.core.contact.collision import ToolGeometry

    xs = np.linspace(0.001, 0.019, 10)  # within one 20 mm cluster cube of the TCP frame
    points = np.c_[xs, np.full(xs.size, 0.01), np.full(xs.size, 0.01)]
    body = ToolGeometry("line", points, np.full(xs.size, 1e-6), np.zeros(xs.size, bool))
    assert len(body.body_clusters.sizes) == 1
    T = np.eye(4)
    T[:3, 3] = [0.1 - 0.001 - reach, 0.0, depth - 0.01]  # the line from `reach` inside the rim outwards, at z = depth
    exhaustive = _PLATE.query(points + T[:3, 3])[0].min()
    assert body_clearance(body, T[None], _PLATE, exact_m=0.0).ok == (exhaustive >= 0.0)


def test_a_body_line_under_a_plates_rim_with_its_sphere_clear_is_inside():
    """The case the rim rule is for: the line's cluster sphere is clear of the sheet and nearest
    its rim, yet its inner samples lie under the plate (inside the mould)."""
    from drapecell.core.contact.collision import ToolGeometry

    xs = np.linspace(0.001, 0.019, 10)
    points = np.c_[xs, np.full(xs.size, 0.01), np.full(xs.size, 0.01)]
    body = ToolGeometry("line", points, np.full(xs.size, 1e-6), np.zeros(xs.size, bool))
    T = np.eye(4)
    T[:3, 3] = [0.1 - 0.005, 0.0, -0.023]  # the line 13 mm under the plate's level, 4 mm of it under the plate
    clusters = body.body_clusters
    d_c, _, _, border = _PLATE.query_border(clusters.centres + T[:3, 3])
    assert border[0] and d_c[0] > clusters.radii[0]  # the sphere is clear of the sheet, nearest its rim
    assert _PLATE.query(points + T[:3, 3])[0].min() < 0.0
    assert not body_clearance(body, T[None], _PLATE, exact_m=0.0).ok


def test_a_tool_under_a_plates_rim_is_inside_and_one_beside_it_is_clear():
    """Both verdicts occur beside a plate's edge (the property above is not vacuous there)."""
    from drapecell.core.contact.collision import ToolGeometry

    g = tool_geometry(combined(), combined().face("stamp"))
    whole = ToolGeometry(g.name, g.points, g.area, np.zeros(len(g.points), bool))
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.1 + 0.05, 0.0, 0.002]  # beyond the rim, the face just above the plate's level
    assert body_clearance(whole, T[None], _PLATE, exact_m=0.0).ok
    T[:3, 3] = [0.1 + 0.02, 0.0, -0.01]  # the face below the plate's level, reaching under its rim
    assert not body_clearance(whole, T[None], _PLATE, exact_m=0.0).ok


@pytest.mark.parametrize("kind", ["squeegee", "roller", "stamp"])
def test_the_culled_face_contact_agrees_with_looking_at_every_face_point(kind):
    """Only poses whose face comes near the mould (or its rim) are looked at point by point: force,
    penetration and touched points are those of the exhaustive computation at every pose."""
    mould = wave_sheet()
    tool = combined()
    geometry = tool_geometry(tool, tool.face(kind))
    poses = np.array(random_poses(5, 120, (-0.005, 0.05)))
    stiffness = area_stiffness(tool.face(kind))
    culled = face_contact(geometry, poses, mould, stiffness)
    area = geometry.area[geometry.working]
    touching = 0
    for k, T in enumerate(poses):
        d, closest, _ = mould.query(geometry.face @ T[:3, :3].T + T[:3, 3])
        pen = np.maximum(-d, 0.0)
        assert culled.force_n[k] == pytest.approx(stiffness * (pen * area).sum(), rel=1e-12, abs=1e-12)
        assert culled.penetration_m[k] == pytest.approx(pen.max(), abs=1e-12)
        assert np.array_equal(culled.touched[k], closest[d <= PRESSING_TOLERANCE_M])
        touching += bool((d <= PRESSING_TOLERANCE_M).any())
    assert 10 < touching < len(poses) - 10  # both kinds of pose were drawn


def test_roller_plan_on_the_omega_stringer_presses_into_the_fillet_and_covers_it(tmp_path):
    from helpers import context

    from drapecell.core.motion.surface_path import CONTACT

    skills, recipe, ctx = context(tmp_path, "omega_stringer", "roller", "  - skill: roller\n    params: {feature: edge-0}\n")
    plan = skills["roller"].plan(ctx, recipe.step_params[0])
    edge = ctx.mould.features().edges[0]
    assert plan.metrics["planned_coverage"] == {"edge-0": 1.0}
    assert 10.0 <= plan.metrics["planned_peak_force_n"] <= 60.0
    assert plan.metrics["min_body_clearance_m"] >= 0.0
    for stroke in plan.strokes:
        # the roller's axis runs along the edge and its contact line sits in the fillet, pressed in
        contact = stroke.face_poses[stroke.path.kind == CONTACT]
        line = np.vstack(edge.polylines)
        tangent = line[-1] - line[0]
        tangent /= np.linalg.norm(tangent)
        assert np.all(np.abs(contact[:, :3, 1] @ tangent) > 0.99)
        d, _, _ = MouldDistance(ctx.mould.mesh).query(contact[:, :3, 3])
        assert np.all(d < 0.0) and np.all(d > -0.002)  # behind the surface by the pressing depth


def test_executed_motion_between_sparse_states_follows_the_plan_shifted_by_the_measured_deviations():
    """States far apart (a sim running 20× real time) on a path that stops at a corner between two
    of them: the rebuilt motion goes through the corner as planned, passes through every state,
    and carries each state's deviation from the plan."""
    from types import SimpleNamespace

    from drapecell.core.contact.judgement import follow_plan

    s = np.linspace(0.0, 1.0, 201)
    corner = np.where(s < 0.5, s, 0.5)[:, None] * np.array([1.0, 0, 0, 0, 0, 0]) + np.where(s < 0.5, 0.0, s - 0.5)[:, None] * np.array(
        [0, 1.0, 0, 0, 0, 0]
    )  # an L: along q0, then q1
    offset = np.array([0, 0, 1e-3, 0, 0, 0])
    picks = [0, 37, 74, 111, 148, 185, 200]  # none at the corner (sample 100)
    states = [SimpleNamespace(q=(corner[i] + offset * (k % 2)).tolist()) for k, i in enumerate(picks)]
    q = follow_plan(states, corner)
    assert len(q) == 201
    assert np.allclose(q[100, :2], [0.5, 0.0], atol=1e-3)  # the corner is kept
    for k, i in enumerate(picks):
        assert np.allclose(q[i], corner[i] + offset * (k % 2))
    # between states the deviation blends linearly
    assert q[55, 2] == pytest.approx(1e-3 * (74 - 55) / 37, abs=1e-9)  # from 1 mrad at state 1 to none at state 2


def test_roller_fillet_frames_find_the_dome_fillets_axis_radius_and_middle(tmp_path):
    """The dome's fillet (R 20 mm, 71.4° bend round a circle): the band's cross-sections give its
    radius, its axis (R above the plate), the middle normal (the bisector) and the bend, all along
    the loop, seam included (the feature's own figures: R 15.4 mm, bend 77.4°)."""
    import json

    from helpers import MOULDS, context

    from drapecell.core.contact.strokes import Workspace
    from drapecell.skills.roller import fillet_frames, resample

    _, _, ctx = context(tmp_path, "dome", "roller", pose="{position: [0, 0, 0], rpy_deg: [0, 0, 0]}")
    ws = Workspace.of(ctx, "test")
    edge = ws.feature("edge-0", "test")
    truth = json.loads((MOULDS / "dome.truth.json").read_text())["edges"][0]
    pts, closed = resample(edge.polylines[0])
    frames = fillet_frames(ws, edge, pts, closed)
    assert closed and frames.radius_m == pytest.approx(truth["radius_m"], abs=0.0015)
    radial = frames.axis[:, :2] / np.linalg.norm(frames.axis[:, :2], axis=1, keepdims=True)
    half = math.radians(truth["bend_angle_deg"]) / 2
    expected_middle = np.c_[radial * math.sin(half), np.full(len(radial), math.cos(half))]
    line_r = math.hypot(*truth["polyline"][0][:2])
    expected_axis_r = line_r + truth["radius_m"] * math.sin(half)
    assert np.abs(np.linalg.norm(frames.axis[:, :2], axis=1) - expected_axis_r).max() < 0.002
    assert np.abs(frames.axis[:, 2] - truth["radius_m"]).max() < 0.002
    angle = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", frames.middle, expected_middle), -1, 1)))
    assert angle.max() < 3.0
    assert math.degrees(frames.half_band_rad) == pytest.approx(math.degrees(half), abs=1.0)
    assert np.abs(np.einsum("ij,ij->i", frames.tangent, frames.middle)).max() < 1e-9
