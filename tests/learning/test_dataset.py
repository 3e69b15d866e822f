"""A tiny dataset build end to end: HDF5 layout, splits, crop, labels; augmentation per recording."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from drapecell.core.learning.augment import AugmentParams
from drapecell.core.learning.dataset import (
    BuildConfig,
    build_dataset,
    load_recordings,
    mould_clouds,
    split_of,
)

TINY = BuildConfig(
    train_moulds=("tray",),
    test_mould="dome",
    recordings_per_mould=3,
    heldout_recordings=1,
    frames=4,
    points=128,
    resolution_scale=0.5,
    seed=1,
)


def _arrays(path) -> dict[str, tuple[bytes, str]]:
    """Every dataset's raw bytes and every group's attributes, by HDF5 path."""
    out: dict[str, tuple[bytes, str]] = {}
    with h5py.File(path, "r") as f:

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                out[name] = (obj[()].tobytes(), str(obj.dtype))
            else:
                out[name] = (repr(sorted((k, str(v)) for k, v in obj.attrs.items())).encode(), "attrs")

        f.visititems(visit)
        out["/"] = (repr(sorted((k, str(v)) for k, v in f.attrs.items())).encode(), "attrs")
    return out


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    path = tmp_path_factory.mktemp("ds") / "tiny.h5"
    cfg = TINY
    calls = []
    report = build_dataset(path, cfg, progress=lambda d, t, w: calls.append((d, t)))
    return path, report, calls


def test_split_is_70_20_10():
    assert [split_of(i, 10) for i in range(10)] == ["train"] * 7 + ["val"] * 2 + ["test"]


def test_build_writes_annotated_recordings(tiny):
    path, report, calls = tiny
    assert calls[-1] == (16, 16) and report.frames == 16 and report.recordings == 4
    recs = load_recordings(path)
    assert sorted(r.split for r in recs) == ["heldout", "train", "train", "val"]
    assert {r.mould for r in recs if r.split == "heldout"} == {"dome"}
    with h5py.File(path, "r") as f:
        box = f["moulds/tray/box"][()]
        assert f.attrs["points"] == 128 and "70/20/10" in f.attrs["split_rule"]
    for r in recs:
        assert r.points.shape == (4, 128, 6) and np.isfinite(r.points).all()
        assert r.tool_truth in ("squeegee", "roller", "stamp", "combined") and r.tool in ("", r.tool_truth)
        if r.mould == "tray":
            assert np.all(r.points[..., :3] >= box[0] - 1e-6) and np.all(r.points[..., :3] <= box[1] + 1e-6)
        assert r.label.max() <= 1
    assert any((r.label == 1).any() for r in recs)  # the tool is in the clouds
    assert set(mould_clouds(path)) == {"tray", "dome"}


def test_a_rebuild_is_byte_identical(tiny, tmp_path):
    """Same config and seed → the same arrays, bit for bit (one seeded generator drives every random
    choice, in a fixed order; nothing depends on thread timing), so a dataset is reproducible
    from the build config its card records."""
    again = tmp_path / "again.h5"
    build_dataset(again, TINY)
    first, second = _arrays(tiny[0]), _arrays(again)
    assert sorted(first) == sorted(second)
    differing = [k for k in first if first[k] != second[k]]
    assert not differing, differing


def test_augmentation_keeps_the_motion_a_single_transform():
    rng = np.random.default_rng(0)
    clouds = rng.random((3, 50, 6)).astype(np.float32)
    params = AugmentParams.draw(rng)
    out = params.apply(clouds)
    A = params.matrix()
    assert np.allclose(out[..., 3:], clouds[..., 3:])
    assert np.allclose(out[..., :3], clouds[..., :3] @ A.T, atol=1e-6)
    motion, motion_aug = clouds[1, :, :3] - clouds[0, :, :3], out[1, :, :3] - out[0, :, :3]
    assert np.allclose(np.linalg.norm(motion_aug, axis=1), params.scale * np.linalg.norm(motion, axis=1), atol=1e-5)
    assert abs(abs(np.linalg.det(A)) - params.scale**3) < 1e-9
