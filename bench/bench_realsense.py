"""Benchmark: the live RealSense backend at 848 × 480, 30 fps — frames sustained, frames dropped,
and the latency from the device's capture stamp to the frame's arrival on the bus, beside a bare
zenoh transfer of the same 2 MB payload measured in the same run.

    .venv/bin/python bench/bench_realsense.py [--seconds 60] [--width 848 --height 480 --fps 30]

The camera is a pyrealsense2 software device (the tests' ``SoftD455``) fed pre-rendered frames of
a box on a checkered table at the frame rate, its colour lens distorting (Brown-Conrady) as a
D455's does, so the backend does all its work: sensors into the SDK's syncer, depth and colour
remapped to their pinhole models, colour aligned to depth, encoded and published. It runs in its
own process, as a driver does; this process subscribes and measures. Latency is the subscriber's
clock at arrival minus the frame's capture stamp (both the machine's system clock). Figures vary
with machine load: they are printed, not asserted.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BASELINE_FRAMES = 90


def serve(args) -> None:
    """The driver side: a bare-payload baseline, then the camera for ``--seconds``."""
    sys.path.insert(0, str(ROOT / "tests" / "hardware"))
    sys.path.insert(0, str(ROOT / "tests"))
    from soft_d455 import SoftD455
    from test_realsense_live import hit, paint, rays

    from drapecell.core.bus import Bus, BusSettings
    from drapecell.core.perception.camera_model import Intrinsics, color_from_depth_camera, look_at
    from drapecell.core.perception.lens import Lens
    from drapecell.drivers.camera.node import CameraNode
    from drapecell.drivers.camera.realsense import RealSenseCamera, RealSenseOptions

    di = Intrinsics.from_fov(args.width, args.height, 87.0, 58.0)
    ci = Intrinsics.from_fov(args.width, args.height, 90.0, 65.0)
    lens = Lens("inverse_brown_conrady", (0.12, -0.03, 0.002, -0.001, 0.0))
    T_world_camera = look_at((0.0, 0.0, 1.0), (0.0, 0.0, 0.0))
    T_depth_color = color_from_depth_camera()
    frames = []
    for k in range(15):  # the box moves 5 mm a frame; the frames repeat every half second
        p, _ = hit(T_world_camera[:3, 3], rays(di, T_world_camera), k)
        T_world_color = T_world_camera @ T_depth_color
        pc, top = hit(T_world_color[:3, 3], rays(ci, T_world_color, lens), k)
        frames.append((np.rint((1.0 - p[..., 2]) / 0.001).astype(np.uint16), paint(pc, top).astype(np.uint8)))
    with Bus.open(BusSettings.loopback(connect=[args.serve])) as bus:
        time.sleep(1.0)  # the subscriber's session is dialled (a bench may pace itself)
        blob = bytes(args.width * args.height * 5)
        for _ in range(BASELINE_FRAMES):
            bus.put("bench/raw", json.dumps({"t": time.time()}).encode() + b"\n" + blob)
            time.sleep(1.0 / args.fps)
        cam = SoftD455(di, ci, T_depth_color, args.fps, color_lens=lens)
        settings = RealSenseOptions(pose="0,0,1,180,0,0", width=args.width, height=args.height, fps=args.fps)
        camera = RealSenseCamera(cam.device, settings, "top", T_world_camera)
        node = CameraNode(bus, "bench", "top", camera)
        node.start()
        cam.run(lambda k: frames[k % len(frames)], count=int(args.seconds * args.fps))
        cam._thread.join()
        time.sleep(0.5)
        node.shutdown()
        camera.close()
        print(json.dumps({"pushed": cam.pushed, "published": camera.frames, "dropped": camera.dropped}), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--width", type=int, default=848)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--fps", type=int, default=30)
    parser.add_argument("--serve", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.serve:
        serve(args)
        return

    from drapecell.core.bus import Bus, BusSettings
    from drapecell.core.messages import decode_rgbd, device_key

    raw, seen = [], []
    lock = threading.Lock()

    def on_raw(_key, payload):
        now = time.time()
        cut = payload.find(b"\n")
        with lock:
            raw.append(now - json.loads(payload[:cut])["t"])

    def on_frame(_key, payload):
        now = time.time()
        header, _, _ = decode_rgbd(payload)
        with lock:
            seen.append((now, header.frame_number, header.dropped, now - header.t_capture))

    with Bus.open(BusSettings.loopback()) as bus:
        handles = [bus.subscribe("bench/raw", on_raw), bus.subscribe(device_key("bench", "camera", "top", "rgbd"), on_frame)]
        cmd = [
            sys.executable,
            __file__,
            "--serve",
            bus.listen_endpoints()[0],
            "--seconds",
            str(args.seconds),
            "--width",
            str(args.width),
            "--height",
            str(args.height),
            "--fps",
            str(args.fps),
        ]
        result = subprocess.run(cmd, capture_output=True, text=True, timeout=args.seconds + 300)
        for h in handles:
            h.close()
    if result.returncode != 0:
        sys.exit(f"driver side failed:\n{result.stderr}")
    driver = json.loads(result.stdout.strip().splitlines()[-1])
    with lock:
        frames = list(seen)
    if len(frames) < 2:
        sys.exit(f"no frames arrived; driver side: {driver}")
    t = np.array([f[0] for f in frames])
    numbers = np.array([f[1] for f in frames])
    latency = np.array([f[3] for f in frames]) * 1000.0
    base = np.array(raw) * 1000.0
    gaps = int(np.sum(np.diff(numbers) - 1))
    fps = (len(frames) - 1) / (t[-1] - t[0])
    print(
        f"live RealSense backend, {args.width} x {args.height} @ {args.fps} fps for {args.seconds:.0f} s "
        f"(software device, colour undistorted and aligned, {args.width * args.height * 5 / 1e6:.1f} MB a frame)"
    )
    print(f"  frames: pushed by the device {driver['pushed']}, on the bus {len(frames)} ({fps:.2f} fps sustained at the subscriber)")
    print(
        f"  dropped: {frames[-1][2]} counted by the driver (frame-number gaps, unpaired, node behind), "
        f"{gaps} gaps seen at the subscriber, {driver['pushed'] - len(frames)} pushed but not received"
    )
    print(
        f"  latency device -> bus: p50 {np.percentile(latency, 50):.1f} ms, p99 {np.percentile(latency, 99):.1f} ms, "
        f"max {latency.max():.1f} ms"
    )
    print(
        f"  baseline, bare zenoh put of the same payload: p50 {np.percentile(base, 50):.1f} ms, "
        f"p99 {np.percentile(base, 99):.1f} ms ({len(base)} payloads); the driver's own share at p50: "
        f"{np.percentile(latency, 50) - np.percentile(base, 50):.1f} ms"
    )


if __name__ == "__main__":
    main()
