"""The drape's quality: the simulated outcome against FlexDraper's tolerances.

Inputs are the design (the fibre net, each cup's target r_mold) and where the cups really
ended (from the drivers' state streams). Each cup's error is split into its in-plane part
(ply placement) and its gap along the normal. The ply between cups is inextensible and follows
its cups (FlexDraper's fast model interpolates from the nearest cups), so the in-plane error
field is interpolated from the cups over the ply: at the outline it is the contour offset, and
its derivative along the fibres turns the fibres — added to the net's own fibre direction, it
gives the draped fibre angle at each checkpoint. That is judged against the design: the fibre
directions the kinematic drape predicts (what a ply book's drape simulation specifies on a
double-curved part). How far the design itself drifts from the nominal orientation (the
mould's reference direction on the surface, turned by the fibre angle) — the shear the surface
forces — is reported beside it, with its own flag, and is not an execution error.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .fishnet import FibreNet, inside_polygon

CONTOUR_TOLERANCE_M = 0.0025  # FlexDraper: ±2.5 mm on the outer contour
FIBRE_ANGLE_TOLERANCE_RAD = math.radians(3.0)  # ±3° at specified points
CONTOUR_SPACING_M = 0.01


@dataclass
class QualityReport:
    contour_offset_max_mm: float
    contour_offset_rms_mm: float
    cup_error_max_mm: float
    cup_gap_max_mm: float  # largest distance along the normal between a cup and its target
    fibre_angle_error_max_deg: float  # draped vs design, over the checkpoints
    nominal_drift_max_deg: float  # design vs nominal orientation (shear-induced; information)
    nominal_drift_ok: bool
    max_shear_deg: float
    locking_angle_deg: float
    cells_over_locking: int
    checkpoints: int
    contour_ok: bool
    fibre_ok: bool
    shear_ok: bool

    @property
    def ok(self) -> bool:
        return self.contour_ok and self.fibre_ok and self.shear_ok

    def as_dict(self) -> dict:
        return {
            **asdict(self),
            "ok": self.ok,
            "contour_tolerance_mm": CONTOUR_TOLERANCE_M * 1000,
            "fibre_tolerance_deg": math.degrees(FIBRE_ANGLE_TOLERANCE_RAD),
        }


def densify(outline: np.ndarray, spacing: float = CONTOUR_SPACING_M) -> np.ndarray:
    points = []
    for a, b in zip(outline, np.roll(outline, -1, axis=0)):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
        points.append(a + (b - a) * (np.arange(n) / n)[:, None])
    return np.vstack(points)


def checkpoints(outline: np.ndarray, inset_m: float = 0.03, rows: int = 3, cols: int = 7) -> np.ndarray:
    """Specified points for the fibre-angle check: a grid over the outline's box, kept inside it with ``inset_m``."""
    lo, hi = outline.min(axis=0) + inset_m, outline.max(axis=0) - inset_m
    gu, gv = np.meshgrid(np.linspace(lo[0], hi[0], cols), np.linspace(lo[1], hi[1], rows))
    uv = np.c_[gu.ravel(), gv.ravel()]
    return uv[inside_polygon(uv, outline)]


def ply_cell_shear(net: FibreNet, outline: np.ndarray) -> np.ndarray:
    """Shear [rad] of the net cells whose centres lie on the ply."""
    shear = net.cell_shear()
    ni, nj = shear.shape
    ii, jj = np.meshgrid(np.arange(ni) - net.i0 + 0.5, np.arange(nj) - net.j0 + 0.5, indexing="ij")
    c, s = math.cos(net.fibre_angle_rad), math.sin(net.fibre_angle_rad)
    uv = net.q0 + net.d * (ii[..., None] * np.array([c, s]) + jj[..., None] * np.array([-s, c]))
    on = inside_polygon(uv.reshape(-1, 2), outline).reshape(ni, nj) & np.isfinite(shear)
    return shear[on]


def _error_field(cup_uv: np.ndarray, errors: np.ndarray):
    from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator

    linear = LinearNDInterpolator(cup_uv, errors)
    nearest = NearestNDInterpolator(cup_uv, errors)

    def field(uv: np.ndarray) -> np.ndarray:
        out = linear(uv)
        missing = ~np.isfinite(out[:, 0])
        if missing.any():
            out[missing] = nearest(uv[missing])
        return out

    return field


def nominal_direction(reference: np.ndarray, normals: np.ndarray, angle_rad: float) -> np.ndarray:
    """The design fibre direction: the reference projected on the tangent plane, turned by the fibre angle."""
    t = reference[None] - (normals @ reference)[:, None] * normals
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    d = math.cos(angle_rad) * t + math.sin(angle_rad) * np.cross(normals, t)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _signed_angle(a: np.ndarray, b: np.ndarray, n: np.ndarray) -> np.ndarray:
    return np.arctan2(np.einsum("ij,ij->i", np.cross(a, b), n), np.einsum("ij,ij->i", a, b))


def assess(
    net: FibreNet,
    surface,
    outline: np.ndarray,
    reference: np.ndarray,
    cup_uv: np.ndarray,
    targets: np.ndarray,
    achieved: np.ndarray,
    locking_angle_rad: float,
) -> QualityReport:
    """Judge the drape: cups at ``achieved`` (A, 3) against their ``targets`` (A, 3), both in base."""
    normals = surface.project(targets).normals
    error = achieved - targets
    gap = np.einsum("ij,ij->i", error, normals)
    in_plane = error - gap[:, None] * normals
    field = _error_field(cup_uv, in_plane)
    contour = densify(outline)
    offsets = np.linalg.norm(field(contour), axis=1)
    points = checkpoints(outline)
    theta = net.fibre_angle_rad
    f1 = np.array([math.cos(theta), math.sin(theta)])
    h = 0.005
    design_dir, _ = net.fibre_directions(points)
    derivative = (field(points + h * f1) - field(points - h * f1)) / (2 * h)
    draped_dir = design_dir + derivative
    draped_dir /= np.linalg.norm(draped_dir, axis=1, keepdims=True)
    at = net.map(points, surface)
    n_at = surface.project(at).normals
    nominal = nominal_direction(np.asarray(reference, dtype=float), n_at, theta)
    draped_error = np.abs(_signed_angle(design_dir, draped_dir, n_at))
    design_error = np.abs(_signed_angle(nominal, design_dir, n_at))
    shear = np.abs(ply_cell_shear(net, outline))
    return QualityReport(
        contour_offset_max_mm=float(offsets.max() * 1000),
        contour_offset_rms_mm=float(np.sqrt(np.mean(offsets**2)) * 1000),
        cup_error_max_mm=float(np.linalg.norm(error, axis=1).max() * 1000),
        cup_gap_max_mm=float(np.abs(gap).max() * 1000),
        fibre_angle_error_max_deg=float(np.degrees(draped_error.max())),
        nominal_drift_max_deg=float(np.degrees(design_error.max())),
        nominal_drift_ok=bool(design_error.max() <= FIBRE_ANGLE_TOLERANCE_RAD),
        max_shear_deg=float(np.degrees(shear.max())),
        locking_angle_deg=float(np.degrees(locking_angle_rad)),
        cells_over_locking=int((shear > locking_angle_rad).sum()),
        checkpoints=len(points),
        contour_ok=bool(offsets.max() <= CONTOUR_TOLERANCE_M),
        fibre_ok=bool(draped_error.max() <= FIBRE_ANGLE_TOLERANCE_RAD),
        shear_ok=bool(shear.max() <= locking_angle_rad),
    )
