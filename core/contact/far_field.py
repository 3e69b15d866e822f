"""Which spheres are certainly clear of the mould, from exact distances kept at the nodes of a grid.

A free move lifts the tool over the mould and sweeps it across, its body sampled every 2 mm of
TCP travel: hundreds of poses, each asking the exact distance of a few dozen sphere centres that
lie centimetres to decimetres from the sheet — where a closest-point query is slowest (ten times a
query near the surface). Consecutive poses put those centres a few millimetres apart.

So the exact signed distance is computed once per node of a grid (:data:`NODE_M` apart) as queries
reach it, and kept. A node whose closest point is on a face (not the sheet's open border) and in
front of it at distance s stands for the ball of radius s about it: the sheet does not enter that
ball and, as the collision check already takes for a cluster's sphere (``body_clearance``), nothing
in it lies behind the sheet. A sphere of radius r whose centre is δ from the node, with
δ + r + margin < s, lies in that ball with ``margin`` to spare: it is clear, and s − δ − r is a
lower bound of its clearance. Spheres not shown clear so are asked of the mould exactly, as before.
"""

from __future__ import annotations

import numpy as np

NODE_M = 0.01  # grid spacing: a centre is at most √3/2 of it from its node
REACH_M = 0.4  # the grid covers the mould's bounding box grown by this on every side (the tool's reach over it)
MAX_NODES = 12_000_000  # a mould too big for a grid at NODE_M gets none (every query exact)
CLEAR_MARGIN_M = 1e-6  # a sample is left out only when its bound clears the mould by this (the queries are float32)


class FarField:
    """Lazily filled grid of exact clearances around one mould (see the module's docstring)."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray, exact) -> None:
        """``lo``/``hi``: the mould's bounding box [m]; ``exact(points)`` → (signed distance,
        closest point on the open border) as ``MouldDistance.query_border`` answers."""
        self.origin = np.asarray(lo, dtype=float) - REACH_M
        self.shape = tuple(int(n) for n in np.ceil((np.asarray(hi, dtype=float) + REACH_M - self.origin) / NODE_M).astype(int) + 1)
        self._exact = exact
        self.usable = int(np.prod(self.shape)) <= MAX_NODES
        # per node: the radius of the clear ball it stands for [m]; NaN: not computed yet, 0: none
        self._ball = np.full(self.shape if self.usable else (1, 1, 1), np.nan, dtype=np.float32)
        self.nodes_computed = 0

    def clear(self, centres: np.ndarray, radii: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
        """(clear, lower bound): which spheres (N centres × 3, N radii [m]) are certainly more than
        ``margin`` [m] clear of the mould with nothing of them behind it, and for those a lower
        bound of their clearance (centre distance less radius); NaN where not shown."""
        centres = np.asarray(centres, dtype=float).reshape(-1, 3)
        radii = np.broadcast_to(np.asarray(radii, dtype=float), len(centres))
        bound = np.full(len(centres), np.nan)
        if not self.usable or len(centres) == 0:
            return np.zeros(len(centres), bool), bound
        cell = np.rint((centres - self.origin) / NODE_M).astype(np.int64)
        inside = np.all((cell >= 0) & (cell < np.asarray(self.shape)), axis=1)
        if not inside.any():
            return np.zeros(len(centres), bool), bound
        at = np.flatnonzero(inside)
        flat = np.ravel_multi_index(tuple(cell[at].T), self.shape)
        balls = self._ball.reshape(-1)
        unknown = np.unique(flat[np.isnan(balls[flat])])
        if len(unknown):
            nodes = self.origin + np.stack(np.unravel_index(unknown, self.shape), axis=1) * NODE_M
            d, on_border = self._exact(nodes)
            # kept CLEAR_MARGIN_M short, so that single precision never rounds a ball up
            balls[unknown] = np.where(on_border | (d <= 0.0), 0.0, np.maximum(d - CLEAR_MARGIN_M, 0.0))
            self.nodes_computed += len(unknown)
        node = self.origin + cell[at] * NODE_M
        lower = balls[flat].astype(float) - np.linalg.norm(centres[at] - node, axis=1) - radii[at]
        ok = lower > margin
        bound[at[ok]] = lower[ok]
        clear = np.zeros(len(centres), bool)
        clear[at[ok]] = True
        return clear, bound
