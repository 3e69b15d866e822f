"""Screenshots of a page in headless Chromium (its software rasteriser, SwiftShader, where there is
no GPU), over the DevTools protocol with the standard library only: the README's picture of the
web viewer during a sim run. ``OUT.png`` gets one file per ``--every`` seconds (OUT.0.png, …).

    .venv/bin/drapecell run examples/recipes/demo_person.yaml --view --view-to web &
    python3 docs/screenshot_web_viewer.py "URL the viewer printed" docs/img/web.png --wait 150 --every 30
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import socket
import struct
import subprocess
import tempfile
import time
import urllib.request


class Ws:
    def __init__(self, url: str) -> None:
        assert url.startswith("ws://")
        hostport, path = url[5:].split("/", 1)
        host, port = hostport.split(":")
        self.sock = socket.create_connection((host, int(port)), timeout=120)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(
            f"GET /{path} HTTP/1.1\r\nHost: {hostport}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n".encode()
        )
        buf = b""
        while b"\r\n\r\n" not in buf:
            buf += self.sock.recv(4096)
        self.rest = buf.split(b"\r\n\r\n", 1)[1]
        self.n = 0

    def _recv(self, n: int) -> bytes:
        while len(self.rest) < n:
            chunk = self.sock.recv(1 << 20)
            if not chunk:
                raise ConnectionError("closed")
            self.rest += chunk
        out, self.rest = self.rest[:n], self.rest[n:]
        return out

    def send(self, obj: dict) -> int:
        self.n += 1
        obj = {"id": self.n, **obj}
        data = json.dumps(obj).encode()
        mask = os.urandom(4)
        head = bytes([0x81])
        if len(data) < 126:
            head += bytes([0x80 | len(data)])
        elif len(data) < 65536:
            head += bytes([0x80 | 126]) + struct.pack(">H", len(data))
        else:
            head += bytes([0x80 | 127]) + struct.pack(">Q", len(data))
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))
        return self.n

    def recv(self) -> dict:
        message = b""
        while True:
            b0, b1 = self._recv(2)
            length = b1 & 0x7F
            if length == 126:
                length = struct.unpack(">H", self._recv(2))[0]
            elif length == 127:
                length = struct.unpack(">Q", self._recv(8))[0]
            message += self._recv(length)
            if b0 & 0x80:
                return json.loads(message)

    def call(self, method: str, **params) -> dict:
        n = self.send({"method": method, "params": params})
        while True:
            reply = self.recv()
            if reply.get("id") == n:
                return reply


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("url")
    ap.add_argument("out")
    ap.add_argument("--wait", type=float, default=60)
    ap.add_argument("--every", type=float, default=15)
    ap.add_argument("--port", type=int, default=9333)
    ap.add_argument("--nice", type=int, default=19, help="the browser's nice level (its rasteriser fills every core)")
    ap.add_argument("--size", default="1400,850", help="the window, W,H pixels (the rasteriser's cost grows with it)")
    a = ap.parse_args()
    profile = tempfile.mkdtemp(prefix="chromium_")
    browser = subprocess.Popen(
        [
            "nice",
            "-n",
            str(a.nice),  # the software rasteriser fills every core: it must yield to the cell it shows
            "chromium",
            "--headless=new",
            "--no-sandbox",
            f"--remote-debugging-port={a.port}",
            f"--user-data-dir={profile}",
            f"--window-size={a.size}",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--ignore-gpu-blocklist",
            "about:blank",
        ],
        stdout=subprocess.DEVNULL,
        stderr=open(a.out + ".chromium.log", "w"),
    )
    try:
        for _ in range(100):
            try:
                pages = json.load(urllib.request.urlopen(f"http://127.0.0.1:{a.port}/json"))
                break
            except OSError:
                time.sleep(0.5)
        page = next(p for p in pages if p["type"] == "page")
        ws = Ws(page["webSocketDebuggerUrl"])
        ws.call("Page.enable")
        ws.call("Page.navigate", url=a.url)
        t0 = time.monotonic()
        k = 0
        while time.monotonic() - t0 < a.wait:
            time.sleep(a.every)
            shot = ws.call("Page.captureScreenshot", format="png")
            data = base64.b64decode(shot["result"]["data"])
            path = a.out.replace(".png", f".{k}.png")
            open(path, "wb").write(data)
            print(f"{time.monotonic() - t0:5.0f} s: {path} ({len(data)} bytes)", flush=True)
            k += 1
        ws.call("Browser.close")
    finally:
        browser.terminate()
        browser.wait(timeout=20)


if __name__ == "__main__":
    main()
