"""The held-out mould is a shape no training mould has: not a moved, turned or mirrored copy, and
no more than a flat plate's worth of either surface lies on the other, however they are placed."""

from __future__ import annotations

import pytest
from drapecell.core.geometry.mesh import Mesh
from drapecell.core.learning.demos import TEST_MOULD, TRAIN_MOULDS, load_mould
from drapecell.core.learning.heldout import MAX_SHARED, shared_surface
from scipy.spatial.transform import Rotation


@pytest.fixture(scope="module")
def heldout():
    return load_mould(TEST_MOULD)


def test_a_turned_moved_mirrored_copy_is_found(heldout):
    """The measure can fail: a training mould turned, moved and mirrored shares all of its surface."""
    tray = load_mould("tray")
    v = tray.vertices @ Rotation.from_rotvec([0.3, -1.2, 2.0]).as_matrix().T + [0.4, -0.2, 0.1]
    v[:, 0] *= -1.0
    got = shared_surface(Mesh(v, tray.faces.copy(), "tray, turned and mirrored"), tray)
    assert got.share > 0.98 and got.rms_m < 0.001
    part = Mesh(heldout.vertices, heldout.faces[: len(heldout.faces) // 2].copy(), "half the held-out mould")
    assert shared_surface(part, heldout).share > 0.9  # a piece of a mould lies on it


@pytest.mark.parametrize("mould", TRAIN_MOULDS)
def test_the_heldout_mould_shares_no_geometry_with_a_training_mould(heldout, mould):
    train = load_mould(mould)
    on_train, on_heldout = shared_surface(heldout, train), shared_surface(train, heldout)
    # Measured: 3.3 / 1.3 / 1.3 % of the dome lies within 3 mm of the tray / omega stringer / blade;
    # of theirs on the dome 40 / 11 / 14 % (the tray's flat floor and flange on the dome's plate).
    assert on_train.share < 0.05, (mould, on_train.share)
    assert on_heldout.share < MAX_SHARED, (mould, on_heldout.share)
    assert on_train.rms_m > 0.03  # far apart on average, at the best placement
