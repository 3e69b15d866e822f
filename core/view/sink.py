"""Where the picture goes: the native viewer on this machine, the web viewer for another machine,
or an ``.rrd`` file (rerun's own format; ``rerun FILE.rrd`` opens it)."""

from __future__ import annotations

import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

from ..errors import DrapecellError

APPLICATION_ID = "drapecell"
DEFAULT_WEB_PORT = 9090  # rerun's web viewer's usual port
DEFAULT_GRPC_PORT = 9876  # rerun's usual gRPC port (the web viewer reads the stream from it)


@dataclass
class Target:
    """``viewer`` (native, spawned here), ``web`` (served over HTTP), or an ``.rrd`` path."""

    kind: str
    path: Path | None = None

    @classmethod
    def parse(cls, text: str) -> "Target":
        if text in ("viewer", "web"):
            return cls(text)
        if text.endswith(".rrd"):
            path = Path(text)
            if not path.parent.is_dir():
                raise DrapecellError(f"--to {text}: directory {path.parent} does not exist")
            return cls("file", path)
        raise DrapecellError(f"--to {text!r}: expected viewer, web or a FILE.rrd path")


def open_recording(target: Target, name: str, *, web_port: int = DEFAULT_WEB_PORT, grpc_port: int = DEFAULT_GRPC_PORT, say=print):
    """A rerun RecordingStream sending to ``target``; says where to look."""
    import rerun as rr

    rec = rr.RecordingStream(APPLICATION_ID, recording_id=name)
    if target.kind == "file":
        rec.save(str(target.path))
        say(f"view: recording to {target.path}")
    elif target.kind == "web":
        try:
            grpc_url = rec.serve_grpc(grpc_port=grpc_port)
            rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=grpc_url)
        except Exception as exc:  # rerun raises its own error types for a port in use
            raise DrapecellError(f"view: cannot serve the web viewer on ports {web_port}/{grpc_port}: {exc}") from exc
        say(
            f"view: web viewer at http://127.0.0.1:{web_port}/?url={quote(grpc_url, safe='')} "
            f"(from another machine: this machine's address instead of 127.0.0.1)"
        )
    else:
        if shutil.which("rerun") is None:  # the viewer comes with rerun-sdk, beside this Python
            os.environ["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])
        try:
            rec.spawn()
        except Exception as exc:  # no viewer binary, or no display to open it on
            raise DrapecellError(f"view: cannot start the native viewer ({exc}); use --to web or --to FILE.rrd") from exc
        say("view: native viewer started")
    return rec


def close_recording(rec) -> None:
    """Flush everything logged so far (an .rrd file gets its footer, a viewer its last data)."""
    rec.flush()
    rec.disconnect()
