"""The ray-cast sim camera: true geometry in depth, D455-like noise, aligned colour, a person."""

from __future__ import annotations

import numpy as np
import pytest

from drapecell.core.errors import MessageError
from drapecell.core.messages import Intrinsics as WireIntrinsics
from drapecell.core.messages import RgbdFrame, decode_rgbd, encode_rgbd
from drapecell.core.perception.align import align_color_to_depth, deproject, to_world
from drapecell.core.perception.camera_model import DepthNoise, d455_color, d455_depth, look_at
from drapecell.core.perception.primitives import LABEL_PERSON, LABEL_STATIC, LABEL_TOOL, box
from drapecell.core.perception.render import Renderer
from drapecell.core.perception.scene import ScriptedPerson, tool_model
from drapecell.plugins.tools import roller

SCALE = 0.25  # 212 × 120: the same optics, fast


def plane_renderer(noise=None, height=1.0, seed=0):
    floor = box((4.0, 4.0, 0.02), (0.5, 0.5, 0.5), np.eye(4))
    floor = floor.transformed(np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -0.01], [0, 0, 0, 1.0]]))
    T = look_at((0.0, 0.0, height), (0.0, 0.0, 0.0))
    return Renderer([floor], T, depth_intrinsics=d455_depth(SCALE), color_intrinsics=d455_color(SCALE), noise=noise, seed=seed)


def test_d455_intrinsics_match_its_field_of_view():
    d = d455_depth()
    assert (d.width, d.height) == (848, 480)
    assert 2 * np.degrees(np.arctan(d.width / 2 / d.fx)) == pytest.approx(87.0, abs=0.2)


def test_depth_of_a_plane_is_its_distance_and_deprojects_onto_it():
    r = plane_renderer(noise=None, height=1.2)
    frame = r.render([])
    assert np.all(frame.depth == 1200)  # z-depth in mm, every pixel
    world = to_world(deproject(frame.depth, r.depth_intrinsics, r.depth_scale), r.T_world_camera)
    assert np.abs(world[..., 2]).max() < 1e-5
    assert np.all(frame.label == LABEL_STATIC)


def test_depth_noise_grows_with_the_square_of_distance():
    spreads = []
    for h in (1.0, 2.0):
        frame = plane_renderer(noise=DepthNoise(dropout=0.0), height=h, seed=3).render([])
        z = frame.depth[frame.depth > 0] * 0.001
        spreads.append(z.std())
    expected = [h * h * 0.08 / (d455_depth(SCALE).fx * 0.095) for h in (1.0, 2.0)]
    assert spreads[1] / spreads[0] == pytest.approx(4.0, rel=0.25)
    assert spreads[1] == pytest.approx(np.hypot(expected[1], 0.001 / np.sqrt(12)), rel=0.25)


def test_tool_pixels_are_labelled_and_aligned_colour_shows_the_tool():
    r = plane_renderer(height=1.0)
    tool = tool_model(roller())
    T = np.diag([1.0, -1.0, -1.0, 1.0])
    T[:3, 3] = (0.05, 0.0, 0.2)  # flange 20 cm above the plane, head down
    frame = r.render([tool.mesh.transformed(T)])
    on_tool = frame.label == LABEL_TOOL
    assert on_tool.sum() > 50
    points = deproject(frame.depth, r.depth_intrinsics, r.depth_scale)
    aligned = align_color_to_depth(points, frame.color, r.color_intrinsics, r.T_depth_color)
    floor_gray = aligned[frame.label == LABEL_STATIC].astype(float)
    assert np.abs(floor_gray[:, 0] - floor_gray[:, 2]).mean() < 6  # grey floor stays grey after alignment
    z_tool = frame.depth[on_tool] * 0.001
    assert z_tool.min() == pytest.approx(0.70, abs=0.003)  # the marker plate, 0.10 m above the flange
    assert 0.76 < z_tool.max() < 0.96  # the grip and fork below it; the roller's contact line is at 0.95 m


def test_scripted_person_walks_its_path_and_is_rendered():
    person = ScriptedPerson([[0.0, -2.0, 0.0], [4.0, 2.0, 0.0]])
    xy, facing = person.position(2.0)
    assert np.allclose(xy, [0.0, 0.0]) and np.allclose(facing, [1.0, 0.0])
    r = plane_renderer(height=2.5)
    frame = r.render([person.mesh(2.0)])
    seen = frame.label == LABEL_PERSON
    assert seen.sum() > 100
    assert (frame.depth[seen] * 0.001).min() == pytest.approx(2.5 - 1.74, abs=0.02)  # top of the head
    assert not (r.render([person.mesh(0.0)]).label == LABEL_PERSON)[frame.label == LABEL_PERSON].all()


def test_rgbd_codec_round_trip_and_size_check():
    h, w = 6, 8
    rng = np.random.default_rng(0)
    color = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    depth = rng.integers(0, 65535, (h, w), dtype=np.uint16)
    header = RgbdFrame(
        seq=4,
        width=w,
        height=h,
        depth_scale=0.001,
        intrinsics=WireIntrinsics(fx=5, fy=5, cx=3.5, cy=2.5),
        T_world_camera=np.eye(4).tolist(),
    )
    payload = encode_rgbd(header, color, depth)
    back, c, d = decode_rgbd(payload)
    assert back.seq == 4 and np.array_equal(c, color) and np.array_equal(d, depth)
    assert payload[payload.index(b"\n") + 1 + h * w * 3 :][:2] == depth[0, 0].astype("<u2").tobytes()
    with pytest.raises(MessageError, match="bytes after the header"):
        decode_rgbd(payload[:-1])
    with pytest.raises(MessageError, match="do not match"):
        encode_rgbd(header, color[:, :-1], depth)
