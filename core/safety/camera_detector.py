"""The depth-camera person detector as its own process: camera frames in, ``Humans`` out.

Detection is heavy (a frame's worth of numpy, a k-d tree, clustering); the safety monitor must
publish its heartbeat every 10 ms whatever the camera does. So detection runs here, beside the
monitor, and reports on ``perception/humans`` as ``camera:<name>`` like any other detector —
an empty list when nobody is seen, nothing while it is still learning the empty cell, so the
monitor treats it as a silent source (and keeps the cell stopped) until it works.
"""

from __future__ import annotations

import threading

import numpy as np

from ..bus import Bus
from ..errors import MessageError
from ..messages import CobotState, Humans, Person, decode, decode_rgbd, device_key, humans_key
from ..robot import load_robot
from .depth_people import DepthPeopleDetector

POINTS_PER_PERSON = 64  # the points of each person nearest the robot, as PROTOCOL asks


def serve_camera_detector(bus: Bus, cell: str, camera: str, robot_name: str, stop: threading.Event) -> None:
    robot = load_robot(robot_name)
    detector = DepthPeopleDetector()
    arms: dict[str, np.ndarray] = {}
    lock = threading.Lock()
    busy = threading.Lock()
    publisher = bus.publisher(humans_key(cell))
    sensor = f"camera:{camera}"
    seq = [0]

    def on_arm(key: str, payload: bytes) -> None:
        try:
            state = decode(CobotState, payload)
        except MessageError:
            return
        with lock:
            arms[key.split("/")[-2]] = np.asarray(state.q, dtype=float)

    def on_frame(_key: str, payload: bytes) -> None:
        if not busy.acquire(blocking=False):
            return  # still on the previous frame: take the newest next time
        try:
            header, _color, depth = decode_rgbd(payload)
            with lock:
                skeletons = [robot.body_points(q) for q in arms.values()]
            people = detector.update(depth, header.depth_scale, header.intrinsics, np.asarray(header.T_world_camera), skeletons)
            if people is None:
                return  # learning the empty cell
            reported = []
            for k, points in enumerate(people):
                if skeletons:
                    from .people import segment_distances

                    d = np.min([segment_distances(points, s[:-1], s[1:]).min(axis=1) for s in skeletons], axis=0)
                    points = points[np.argsort(d)[:POINTS_PER_PERSON]]
                reported.append(Person(id=f"{sensor}-{k}", points=points[:POINTS_PER_PERSON].tolist()))
            seq[0] += 1
            publisher.put(Humans(seq=seq[0], people=reported, sensor=sensor))
        except MessageError:
            return
        finally:
            busy.release()

    handles = [
        bus.subscribe(f"drapecell/{cell}/cobot/*/state", on_arm),
        bus.subscribe(device_key(cell, "camera", camera, "rgbd"), on_frame),
    ]
    try:
        stop.wait()
    finally:
        for handle in handles:
            handle.close()
        publisher.close()
