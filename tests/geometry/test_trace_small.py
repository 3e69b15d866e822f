"""A band spanning less than half a step traces to one line at most four spans long: what feature
extraction relies on to skip tracing such specks (a CAD export has thousands)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from drapecell.core.geometry.polyline import polyline_length, trace_polylines


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    n=st.integers(2, 40),
    step=st.floats(0.002, 0.01),
    span_share=st.floats(0.01, 0.499),
    radius_factor=st.floats(0.72, 3.0),
)
def test_a_band_under_half_a_step_traces_to_one_short_line(seed, n, step, span_share, radius_factor):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-1.0, 1.0, (n, 3))
    diag = float(np.linalg.norm(np.ptp(pts, axis=0)))
    pts *= span_share * step / max(diag, 1e-12)  # bounding-box diagonal = span_share × step
    span = float(np.linalg.norm(np.ptp(pts, axis=0)))
    lines = trace_polylines(pts, step, step * radius_factor)
    assert len(lines) <= 1
    assert sum(polyline_length(line) for line in lines) <= 4.0 * span + 1e-12
