"""Arrays to an ``.npz`` file at the fastest deflate level.

A run's planned trajectories and a plan folder's ``trajectories.npz`` run to a hundred MB for a
whole mould; numpy's ``savez_compressed`` (deflate level 6) took seconds of a run's start and as
long as a plan's collision checks, for a file a few per cent smaller than level 1 writes.
``np.load`` reads the result as any ``.npz``.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np


def savez_fast(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` to ``path`` (``name.npy`` members, deflate level 1, no pickles)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        for name, array in arrays.items():
            with z.open(f"{name}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(array), allow_pickle=False)
