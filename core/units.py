"""Units: SI everywhere inside; people type degrees only in fields named ``*_deg``.

One place for the conversions so that no module multiplies by a bare ``0.0174...``.
"""

from __future__ import annotations

import math

import numpy as np

MM = 1e-3  # [m] one millimetre
DEG = math.pi / 180.0  # [rad] one degree


def deg_to_rad(value_deg):
    """Degrees (a number or array-like) to radians; arrays come back as float ndarrays."""
    if isinstance(value_deg, (int, float)):
        return float(value_deg) * DEG
    return np.asarray(value_deg, dtype=float) * DEG


def rad_to_deg(value_rad):
    """Radians to degrees, for messages and pictures meant for people."""
    if isinstance(value_rad, (int, float)):
        return float(value_rad) / DEG
    return np.asarray(value_rad, dtype=float) / DEG
