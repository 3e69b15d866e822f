"""The bus: the only module that imports zenoh.

Sessions follow the wire protocol (docs/protocol.md): by default an embedded peer on loopback (tcp/127.0.0.1, a free
port, multicast scouting off, link lease about 1 s so a hung peer is noticed in about a
second); a real cell passes its own JSON5 config. Everything above this module sees key
strings, bytes and typed messages, never zenoh objects, so a driver could be written against
the protocol in any language and the rest of the code never learns zenoh's API.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from .errors import BusError, MessageError
from .limits import COMMAND_ACK_TIMEOUT_S, ZENOH_LEASE_S
from .messages import Ack, Message, decode, encode

LOOPBACK = "127.0.0.1"


def free_port() -> int:
    """A TCP port free on loopback right now (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


@dataclass
class BusSettings:
    """How to open a session: either a user's zenoh config file, or a loopback peer."""

    config_file: Path | None = None
    mode: str = "peer"
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    lease_s: float = ZENOH_LEASE_S

    @classmethod
    def loopback(cls, *, listen_port: int | None = None, connect: list[str] | None = None) -> "BusSettings":
        """A loopback peer: listens on ``listen_port`` (or a port the OS picks) and dials ``connect``."""
        port = free_port() if listen_port is None else listen_port
        return cls(listen=[f"tcp/{LOOPBACK}:{port}"], connect=list(connect or []))

    def zenoh_config(self) -> "zenoh.Config":
        if self.config_file is not None:
            try:
                config = zenoh.Config.from_file(str(self.config_file))
            except Exception as exc:  # zenoh raises its own error type with the parse message
                raise BusError(f"{self.config_file}: not a usable zenoh config: {exc}") from exc
            _resolve_files(config, Path(self.config_file).parent)
            if self.connect:
                # a helper process beside the session that owns this config (the safety monitor
                # beside the runtime): same identity settings, but it dials and listens as told
                config.insert_json5("connect/endpoints", json.dumps(self.connect))
                config.insert_json5("listen/endpoints", json.dumps(self.listen))
            return config
        for endpoint in self.listen + self.connect:
            host = endpoint.split("/", 1)[-1].rsplit(":", 1)[0]
            if not host.startswith("127."):
                raise BusError(f"endpoint {endpoint!r}: the built-in settings use loopback only; pass --zenoh CONFIG for a real cell")
        config = zenoh.Config()
        config.insert_json5("mode", json.dumps(self.mode))
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("listen/endpoints", json.dumps(self.listen))
        config.insert_json5("connect/endpoints", json.dumps(self.connect))
        config.insert_json5("transport/link/tx/lease", str(int(self.lease_s * 1000)))
        config.insert_json5("transport/link/tx/keep_alive", "4")
        return config


# Config entries naming files; zenoh reads them relative to the working directory, a cell's
# operators expect them relative to the config file that names them.
FILE_KEYS = (
    "transport/auth/usrpwd/dictionary_file",
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/connect_private_key",
    "transport/link/tls/connect_certificate",
)


def _resolve_files(config: "zenoh.Config", base: Path) -> None:
    for key in FILE_KEYS:
        try:
            value = json.loads(config.get_json(key))
        except Exception:  # noqa: BLE001 - the key is not set in this config
            continue
        if isinstance(value, str) and value and not Path(value).is_absolute():
            config.insert_json5(key, json.dumps(str((base / value).resolve())))


class Subscription:
    """A handle that undeclares its zenoh entity when closed."""

    def __init__(self, entity) -> None:
        self._entity = entity

    def close(self) -> None:
        if self._entity is not None:
            try:
                self._entity.undeclare()
            except Exception:  # noqa: BLE001 - already gone with its session
                pass
            self._entity = None


class Publisher:
    """A declared publisher for one key: cheaper than ``Bus.put`` at 100+ Hz."""

    def __init__(self, publisher) -> None:
        self._publisher = publisher

    def put(self, message: Message | bytes) -> None:
        payload = message if isinstance(message, bytes) else encode(message)
        self._publisher.put(payload)

    def close(self) -> None:
        self._publisher.undeclare()


class Bus:
    """One zenoh session and the handful of patterns the cell uses."""

    def __init__(self, session, settings: BusSettings, config=None) -> None:
        self._session = session
        self.settings = settings
        self._config = config
        self._closed = False
        self._lock = threading.Lock()

    @classmethod
    def open(cls, settings: BusSettings) -> "Bus":
        config = settings.zenoh_config()
        try:
            session = zenoh.open(config)
        except Exception as exc:
            where = settings.config_file or ", ".join(settings.listen + settings.connect)
            raise BusError(f"cannot open zenoh session ({where}): {exc}") from exc
        return cls(session, settings, config)

    # --- identity and links ------------------------------------------------------------------
    @property
    def id(self) -> str:
        return str(self._session.info.zid())

    def listen_endpoints(self) -> list[str]:
        """Where this session listens (what a co-located process should be told to connect to)."""
        if self.settings.config_file is None or self._config is None:
            return self.settings.listen
        endpoints = json.loads(self._config.get_json("listen/endpoints") or "[]")
        if isinstance(endpoints, dict):  # zenoh's default: one list per mode
            endpoints = endpoints.get(json.loads(self._config.get_json("mode") or '"peer"'), [])
        usable = []
        for endpoint in endpoints:
            locator, _, port = endpoint.rpartition(":")
            if port in ("0", ""):
                continue  # a port the OS picks cannot be dialled from outside
            proto, _, host = locator.partition("/")
            if host in ("[::]", "0.0.0.0"):
                host = LOOPBACK  # a wildcard listener is reachable on loopback from this machine
            usable.append(f"{proto}/{host}:{port}")
        return usable

    def peers(self) -> list[str]:
        return [str(z) for z in self._session.info.peers_zid()] + [str(z) for z in self._session.info.routers_zid()]

    # --- publish / subscribe ----------------------------------------------------------------
    def publisher(self, key: str, *, urgent: bool = False) -> Publisher:
        """``urgent``: the safety heartbeat — zenoh's real-time priority, sent at once (not batched),
        so it overtakes a large command travelling on the same link instead of queueing behind it."""
        if urgent:
            return Publisher(
                self._session.declare_publisher(
                    key, encoding=zenoh.Encoding.APPLICATION_JSON, priority=zenoh.Priority.REAL_TIME, express=True
                )
            )
        return Publisher(self._session.declare_publisher(key, encoding=zenoh.Encoding.APPLICATION_JSON))

    def put(self, key: str, message: Message | bytes) -> None:
        payload = message if isinstance(message, bytes) else encode(message)
        self._session.put(key, payload)

    def subscribe(self, key: str, on_sample: Callable[[str, bytes], None]) -> Subscription:
        """Call ``on_sample(key, payload)`` from zenoh's thread for each publication on ``key``."""

        def callback(sample) -> None:
            on_sample(str(sample.key_expr), sample.payload.to_bytes())

        return Subscription(self._session.declare_subscriber(key, callback))

    # --- commands: queries answered by an Ack -------------------------------------------------
    def serve(self, key: str, handler: Callable[[bytes], Message]) -> Subscription:
        """Answer every query on ``key`` with ``handler(payload)``; a handler error becomes a rejecting Ack."""

        def callback(query) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            try:
                reply = handler(payload)
            except Exception as exc:  # noqa: BLE001 - a driver never crashes on input
                reply = Ack(accepted=False, reason=f"internal error: {type(exc).__name__}: {exc}")
            query.reply(query.key_expr, encode(reply), encoding=zenoh.Encoding.APPLICATION_JSON)

        return Subscription(self._session.declare_queryable(key, callback, complete=True))

    def request(self, key: str, message: Message | bytes, timeout_s: float = COMMAND_ACK_TIMEOUT_S) -> bytes:
        """Send a query and return the first reply's payload; BusError when nobody answers."""
        payload = message if isinstance(message, bytes) else encode(message)
        sent = time.monotonic()
        replies = self._session.get(key, payload=payload, timeout=timeout_s)
        for reply in replies:
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
            raise BusError(f"{key}: error reply: {reply.err.payload.to_string()}")
        waited = time.monotonic() - sent
        if waited < 0.5 * timeout_s:
            # the query ended early with no answer: the one who would answer went away meanwhile
            raise BusError(f"{key}: no reply (nobody answered after {waited:.2f} s: the driver went away, or never served this key)")
        raise BusError(f"{key}: no reply within {timeout_s:.1f} s (is the driver running and allowed to answer?)")

    def command(self, key: str, message: Message, timeout_s: float = COMMAND_ACK_TIMEOUT_S) -> Ack:
        """A query whose reply must be an ``Ack``."""
        raw = self.request(key, message, timeout_s)
        try:
            return decode(Ack, raw)
        except MessageError as exc:
            raise BusError(f"{key}: malformed acknowledgement: {exc}") from exc

    # --- liveliness -------------------------------------------------------------------------
    def token(self, key: str) -> Subscription:
        """Declare a liveliness token: it vanishes when this process dies or hangs past the lease."""
        return Subscription(self._session.liveliness().declare_token(key))

    def watch_alive(self, key_expr: str, on_change: Callable[[str, bool], None]) -> Subscription:
        """``on_change(key, alive)`` for every token matching ``key_expr``, including those already there."""

        def callback(sample) -> None:
            on_change(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        return Subscription(self._session.liveliness().declare_subscriber(key_expr, callback, history=True))

    def alive(self, key_expr: str, timeout_s: float = 1.0) -> list[str]:
        """The liveliness tokens matching ``key_expr`` right now."""
        return sorted(str(r.ok.key_expr) for r in self._session.liveliness().get(key_expr, timeout=timeout_s) if r.ok)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._session.close()

    def __enter__(self) -> "Bus":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
