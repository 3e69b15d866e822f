"""The depth person detector on frames from the project's own ray-casting camera: it finds a
scripted person, ignores the moving arm, and reports nothing in an empty cell."""

from __future__ import annotations

import numpy as np
import pytest

from drapecell.core.perception.cell_scene import CellScene
from drapecell.core.perception.scene import ScriptedPerson, robot_mesh
from drapecell.core.robot import HOME_JOINTS_RAD, load_robot
from drapecell.core.safety.depth_people import DepthPeopleDetector, DetectorParams

ROBOT = load_robot("ur10")


@pytest.fixture(scope="module")
def renderer():
    scene = CellScene(camera_eye=(-1.2, 1.6, 1.6), camera_target=(-0.9, 0.0, -0.3), resolution_scale=0.5, seed=3)
    return scene.renderer()


def frame(renderer, q, person: ScriptedPerson | None = None, t: float = 0.0):
    moving = [robot_mesh(ROBOT, q)]
    if person is not None:
        moving.append(person.mesh(t))
    raw = renderer.render(moving, t)
    return raw.depth


def detect(detector, renderer, depth, q):
    return detector.update(depth, renderer.depth_scale, renderer.depth_intrinsics, renderer.T_world_camera, [ROBOT.body_points(q)])


def test_finds_a_person_and_not_the_moving_arm(renderer):
    detector = DepthPeopleDetector(DetectorParams(background_frames=4, stride=2))
    rng = np.random.default_rng(0)
    for k in range(4):  # learning: an empty cell, the arm moving a little
        q = HOME_JOINTS_RAD + rng.normal(0.0, 0.05, 6)
        assert detect(detector, renderer, frame(renderer, q), q) is None
    q_far = HOME_JOINTS_RAD + np.array([0.6, 0.3, -0.3, 0.2, 0.1, 0.0])  # the arm somewhere it never was
    assert detect(detector, renderer, frame(renderer, q_far), q_far) == []
    person = ScriptedPerson(np.array([[0.0, -1.6, -0.9], [1.0, -1.6, -0.8]]), floor_z=-0.75)
    found = detect(detector, renderer, frame(renderer, q_far, person, 0.5), q_far)
    assert len(found) == 1
    truth_xy, _ = person.position(0.5)
    centre = found[0].mean(axis=0)
    assert np.linalg.norm(centre[:2] - truth_xy) < 0.3, (centre, truth_xy)
    assert found[0][:, 2].max() > 0.3  # a standing body, not a floor speck


def test_the_cameras_person_walks_the_same_timeline_as_the_scripted_detectors():
    from drapecell.core.safety.scripted_person import position_at, timeline

    path = [[-4.0, -1.6], [-2.0, -1.2], [-0.9, -0.8]]
    rows = np.asarray(timeline(path, 1.2, 1.0, 2.0, True))
    person = ScriptedPerson(rows, floor_z=-0.75)
    waypoints = np.asarray(path)
    for t in np.linspace(0.0, rows[-1, 0], 40):
        expected = position_at(waypoints, 1.2, 2.0, True, t - 1.0) if t >= 1.0 else waypoints[0]
        if expected is None:
            expected = waypoints[0]
        assert np.allclose(person.position(t)[0], expected, atol=1e-9)
