"""Draping tool specifications: geometry, TCP frame and limits of each tool a cell can carry.

The concrete tools are plugins (``drapecell_register_tools``); these types are what every
plugin, skill and selector agrees on. A TCP frame is the 4 × 4 pose of the tool's working point
in the robot flange frame (z along the pressing direction, x along the stroke). Contact tools
touch the ply beside a person, so their limits may not exceed the collaborative caps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from .limits import COLLABORATIVE_MAX_FORCE_N, COLLABORATIVE_TCP_SPEED_M_S

if TYPE_CHECKING:
    from .contact.collision import ToolGeometry


def tcp_offset(z_m: float, x_m: float = 0.0) -> np.ndarray:
    """A TCP ``z_m`` out along the flange axis (and ``x_m`` sideways), same orientation."""
    T = np.eye(4)
    T[0, 3], T[2, 3] = x_m, z_m
    return T


@dataclass(frozen=True)
class ToolLimits:
    """How fast and how hard a tool may work [m/s, N]."""

    max_speed_m_s: float
    max_force_n: float
    min_force_n: float = 0.0  # below this the tool does not consolidate the ply

    def __post_init__(self) -> None:
        if not (self.max_speed_m_s > 0 and self.max_force_n > 0 and 0 <= self.min_force_n <= self.max_force_n):
            raise ValueError(f"tool limits need 0 < speed, 0 <= min force <= max force; got {self}")


@runtime_checkable
class ContactFace(Protocol):
    """What the contact-planning library needs of one working face, whatever its kind.

    A tool kind added by a plugin implements this on its spec; nothing in drapecell asks a spec
    for its class. ``surface_samples()`` is the face and body sampled in the face's TCP frame
    (see :class:`drapecell.core.contact.collision.ToolGeometry`), ``area_stiffness_n_m3()`` the
    pressing stiffness per unit contact area of the face on the ply stack [N/m³] (the force model
    integrates ``k · depth · dA`` over the samples behind the mould surface).
    """

    name: str
    kind: str
    contact: bool
    tcp_from_flange: np.ndarray
    limits: ToolLimits

    @property
    def working_width_m(self) -> float: ...

    def surface_samples(self) -> "ToolGeometry": ...

    def area_stiffness_n_m3(self) -> float: ...


def tool_faces(tool: Any) -> tuple[Any, ...]:
    """The working faces of a tool: a multi-face tool's ``faces``, else the tool itself."""
    faces = getattr(tool, "faces", None)
    return tuple(faces) if faces else (tool,)


def face_of(tool: Any, kind: str) -> Any | None:
    """The face of ``tool`` of tool kind ``kind`` (the tool itself for a single-face tool), or None."""
    return next((f for f in tool_faces(tool) if getattr(f, "kind", None) == kind), None)


def is_multi_face(tool: Any) -> bool:
    """Whether ``tool`` carries several faces (switching between them needs no tool change)."""
    return bool(getattr(tool, "faces", None))


def _silicone() -> float:
    from .contact.force import silicone_stiffness

    return silicone_stiffness()


def _check_common(spec) -> None:
    T = np.asarray(spec.tcp_from_flange, dtype=float)
    if T.shape != (4, 4) or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise ValueError(f"tool {spec.name!r}: tcp_from_flange must be a 4 × 4 rigid transform")
    if spec.contact:
        if spec.limits.max_speed_m_s > COLLABORATIVE_TCP_SPEED_M_S + 1e-12:
            raise ValueError(
                f"tool {spec.name!r}: max speed {spec.limits.max_speed_m_s} m/s exceeds the collaborative cap "
                f"{COLLABORATIVE_TCP_SPEED_M_S} m/s for contact tools"
            )
        if spec.limits.max_force_n > COLLABORATIVE_MAX_FORCE_N + 1e-12:
            raise ValueError(
                f"tool {spec.name!r}: max force {spec.limits.max_force_n} N exceeds the collaborative cap {COLLABORATIVE_MAX_FORCE_N} N"
            )


def _positive(spec, **values: float) -> None:
    for key, v in values.items():
        if not v > 0:
            raise ValueError(f"tool {spec.name!r}: {key} must be positive, got {v}")


@dataclass(frozen=True)
class SqueegeeSpec:
    """A flat blade drawn over outside edges (RWTH): it presses the ply round the edge."""

    name: str
    blade_width_m: float
    blade_thickness_m: float
    tip_radius_m: float  # rounding of the blade's working edge
    tcp_from_flange: np.ndarray = field(compare=False)
    limits: ToolLimits
    kind: str = "squeegee"
    contact: bool = True

    def __post_init__(self) -> None:
        _positive(self, blade_width_m=self.blade_width_m, blade_thickness_m=self.blade_thickness_m, tip_radius_m=self.tip_radius_m)
        _check_common(self)

    @property
    def working_width_m(self) -> float:
        return self.blade_width_m

    def surface_samples(self) -> "ToolGeometry":
        from .contact.collision import squeegee_geometry

        return squeegee_geometry(self)

    def area_stiffness_n_m3(self) -> float:
        from .contact.force import blade_stiffness

        return blade_stiffness()


@dataclass(frozen=True)
class RollerSpec:
    """A silicone roller pressed into inside edges (RWTH); it reaches the bottom of a fillet only
    when its radius is no larger than the fillet's."""

    name: str
    radius_m: float
    width_m: float
    tcp_from_flange: np.ndarray = field(compare=False)  # at the roller's contact line
    limits: ToolLimits
    kind: str = "roller"
    contact: bool = True

    def __post_init__(self) -> None:
        _positive(self, radius_m=self.radius_m, width_m=self.width_m)
        _check_common(self)

    @property
    def working_width_m(self) -> float:
        return self.width_m

    def surface_samples(self) -> "ToolGeometry":
        from .contact.collision import roller_geometry

        return roller_geometry(self)

    def area_stiffness_n_m3(self) -> float:
        return _silicone()


@dataclass(frozen=True)
class StampSpec:
    """A silicone stamp for large areas (RWTH); its curved face allows a roll-off motion."""

    name: str
    length_m: float
    width_m: float
    rolloff_radius_m: float  # radius of the curved face it rolls off on
    tcp_from_flange: np.ndarray = field(compare=False)
    limits: ToolLimits
    kind: str = "stamp"
    contact: bool = True

    def __post_init__(self) -> None:
        _positive(self, length_m=self.length_m, width_m=self.width_m, rolloff_radius_m=self.rolloff_radius_m)
        _check_common(self)

    @property
    def working_width_m(self) -> float:
        return min(self.length_m, self.width_m)

    def surface_samples(self) -> "ToolGeometry":
        from .contact.collision import stamp_geometry

        return stamp_geometry(self)

    def area_stiffness_n_m3(self) -> float:
        return _silicone()


ContactTool = SqueegeeSpec | RollerSpec | StampSpec


@dataclass(frozen=True)
class CombinedToolSpec:
    """One end effector with several faces (RWTH's combined tool), so no tool change is needed;
    each face is a full contact-tool spec with its own TCP frame."""

    name: str
    faces: tuple[ContactTool, ...]
    kind: str = "combined"
    contact: bool = True

    def __post_init__(self) -> None:
        if not self.faces:
            raise ValueError(f"tool {self.name!r}: a combined tool needs at least one face")
        names = [f.name for f in self.faces]
        if len(set(names)) != len(names):
            raise ValueError(f"tool {self.name!r}: face names must be unique, got {names}")

    def face(self, kind: str) -> ContactTool | None:
        return face_of(self, kind)


@dataclass(frozen=True)
class SuctionGridSpec:
    """FlexDraper's drape tool: rows × cols suction cups on linear actuators, passive ball joints
    and interlinks; it carries a whole ply, preshapes it and drapes it in a wave."""

    name: str
    rows: int = 10
    cols: int = 12
    pitch_m: float = 0.110
    stroke_m: float = 0.150
    cup_diameter_m: float = 0.060
    cup_tilt_max_rad: float = math.radians(40.0)  # ball joints turn up to ±40°
    tcp_from_flange: np.ndarray = field(default_factory=lambda: tcp_offset(0.45), compare=False)  # grid centre, cups retracted
    limits: ToolLimits = ToolLimits(max_speed_m_s=0.25, max_force_n=140.0)
    actuator_speed_m_s: float = 0.1
    kind: str = "suction_grid"
    contact: bool = False  # it holds the ply by suction; it does not press on it

    def __post_init__(self) -> None:
        if self.rows < 2 or self.cols < 2:
            raise ValueError(f"tool {self.name!r}: a grid needs at least 2 × 2 cups")
        _positive(self, pitch_m=self.pitch_m, stroke_m=self.stroke_m, cup_diameter_m=self.cup_diameter_m)
        _check_common(self)

    @property
    def span_m(self) -> tuple[float, float]:
        """Centre-to-centre extent of the outer cups (along cols, along rows) [m]."""
        return ((self.cols - 1) * self.pitch_m, (self.rows - 1) * self.pitch_m)

    def cup_positions(self) -> np.ndarray:
        """(rows·cols, 3) cup centres in the TCP frame, cups retracted (z = 0)."""
        x = (np.arange(self.cols) - (self.cols - 1) / 2) * self.pitch_m
        y = (np.arange(self.rows) - (self.rows - 1) / 2) * self.pitch_m
        gx, gy = np.meshgrid(x, y)
        return np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)]


ToolSpec = SqueegeeSpec | RollerSpec | StampSpec | CombinedToolSpec | SuctionGridSpec


def tool_record(spec: Any) -> dict[str, Any]:
    """The mounted tool as a run record keeps it, so a viewer draws it without the plugin that
    made it: its name and kind, its flange→TCP transform (4 × 4 [m]) and, for a suction grid,
    its cup centres in the TCP frame (retracted, row-major [m]), cup diameter [m] and stroke [m]."""
    record: dict[str, Any] = {
        "name": str(getattr(spec, "name", "")),
        "kind": str(getattr(spec, "kind", "")),
        "tcp_from_flange": np.asarray(getattr(spec, "tcp_from_flange", np.eye(4)), dtype=float).tolist(),
    }
    if callable(getattr(spec, "cup_positions", None)):
        record.update(
            rows=int(spec.rows),
            cols=int(spec.cols),
            cups_tcp=np.asarray(spec.cup_positions(), dtype=float).tolist(),
            cup_diameter_m=float(spec.cup_diameter_m),
            stroke_m=float(spec.stroke_m),
        )
    return record
