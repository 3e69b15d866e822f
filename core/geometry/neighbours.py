"""Fixed-radius neighbour pairs: every (centre, point) pair within a radius, as two flat arrays.

A k-d tree's ball query answers with one Python list per centre; the geometry steps that use it
(quadric fits, normal averaging, ball unions, T-junction search) want the pairs as arrays to work
on at once, so the lists are flattened here at C speed, once for all of them.
"""

from __future__ import annotations

from itertools import chain
from typing import Any

import numpy as np
from scipy.spatial import cKDTree


def ball_pairs(tree: cKDTree, centres: np.ndarray, radius: float | np.ndarray, **query: Any) -> tuple[np.ndarray, np.ndarray]:
    """(owner, index): for every point of ``tree`` within ``radius`` [m] of a centre, that
    centre's row in ``centres`` and the point's index in the tree (``query``: passed on to
    ``query_ball_point``, e.g. ``workers`` or ``return_sorted``)."""
    balls = tree.query_ball_point(np.atleast_2d(centres), radius, **query)
    counts = np.fromiter(map(len, balls), dtype=np.int64, count=len(balls))
    owner = np.repeat(np.arange(len(balls)), counts)
    index = np.fromiter(chain.from_iterable(balls), dtype=np.int64, count=int(counts.sum()))
    return owner, index
