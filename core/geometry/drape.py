"""A quick drapability estimate: how much a woven ply must shear to lie on an area.

With shear-free generator fibres laid from a start point, the shear at a point is about the
integral of Gaussian curvature over the fibre-net rectangle back to the start (in radians).
Starting at the area's centroid, the worst point is a corner of the quadrant with the most
integrated curvature, so the largest quadrant integral is the predicted maximum shear.
"""

from __future__ import annotations

from .features import AreaFeature


def predicted_max_shear_rad(area: AreaFeature) -> float:
    """Predicted largest fabric shear [rad] when draping ``area`` from its centroid."""
    return float(max(abs(q) for q in area.quadrant_gaussian))
