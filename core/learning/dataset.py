"""The point-cloud dataset: demonstrations rendered, preprocessed and written to HDF5.

Layout (one file)::

    attrs: points (M), fps, split rule, moulds, build config (JSON)
    moulds/<name>/cad           M × 6  the mould's own point cloud (for the "M" model variants)
    moulds/<name>/box           2 × 3  crop box [m]
    recordings/<id>/points      T × M × 6  float32  XYZ [m, mould frame] + RGB 0..1
    recordings/<id>/label       T × M  uint8       what each point is (0 mould/table, 1 tool), sim truth
    recordings/<id>/T_world_flange, T_world_tcp   T × 4 × 4  true tool poses
    recordings/<id>/aruco_T_world_flange          T × 4 × 4  the marker's estimate (NaN: not seen)
    recordings/<id> attrs: mould, tool (from the marker), tool_truth, face, feature, feature_kind, split,
                           speed_m_s, person (-1: nobody's habits), style (JSON: the recording's Style)
    people                      JSON: each person's profile (builds with people > 0)

People: with ``people`` P > 0, recording r of every mould is made by person r mod P, whose
habits (``people.Person``) are drawn from (build seed, person index) alone, so the same person
works every mould, the held-out one included, as a laminator would. With P = 0 each recording's
style is drawn on its own (the builds before people, the shipped model's among them).

Split: the held-out mould's recordings are ``heldout`` (never trained on); each training mould's
recordings are shuffled and split 70 / 20 / 10 into ``train`` / ``val`` / ``test``.

Reproducibility: every random choice is drawn from a generator seeded by (build seed, mould name,
recording index, purpose), never from one stream shared across recordings, Python's ``hash`` or
set/dict order. So a build is byte-identical to another with the same config, and recording r of a
mould is the same whichever other moulds or how many recordings are built (a test rebuilds only the
held-out mould's first recordings and re-evaluates the shipped model on exactly those).
"""

from __future__ import annotations

import json
import zlib
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..perception.aruco import detect_tools, pose_error
from ..perception.cloud import Box, farthest_point_sample, sample_cloud
from .people import Person
from .demos import (
    TEST_MOULD,
    TRAIN_MOULDS,
    Surface,
    default_tools,
    demo_renderer,
    load_mould,
    mould_features,
    plan_demonstration,
    record,
)

SPLIT_RULE = "held-out mould → heldout; each training mould's recordings shuffled, 70/20/10 → train/val/test"


@dataclass
class BuildConfig:
    train_moulds: tuple[str, ...] = TRAIN_MOULDS
    test_mould: str = TEST_MOULD
    recordings_per_mould: int = 10
    heldout_recordings: int = 6
    frames: int = 60  # per recording, 30 fps
    points: int = 2048  # M
    resolution_scale: float = 1.0  # 1.0 = 848 × 480
    voxel_m: float = 0.008
    seed: int = 0
    people: int = 6  # laminators with their own habits, recording r by person r mod people; 0: nobody's habits


@dataclass
class BuildReport:
    path: str
    recordings: int
    frames: int
    splits: dict[str, int]
    marker_seen: float  # share of frames with the tool's marker detected
    tool_identified: float  # share of recordings whose marker vote names the true tool
    flange_error_mm: dict[str, float] = field(default_factory=dict)  # median / p90 translation
    flange_error_deg: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0


def seeded(seed: int, mould: str, *keys: int | str) -> np.random.Generator:
    """A generator for one purpose of one mould (and recording): seeded by the build seed, a CRC of
    the names (stable across processes, unlike ``hash``) and the indices, independent of every
    other recording's draws."""
    words = [int(seed), zlib.crc32(mould.encode())] + [k if isinstance(k, int) else zlib.crc32(k.encode()) for k in keys]
    return np.random.default_rng(np.random.SeedSequence(words))


def build_people(cfg: BuildConfig) -> list[Person]:
    """The build's laminators: person p drawn from (build seed, p) alone, the same whatever moulds
    or how many recordings are built."""
    return [Person.draw(p, seeded(cfg.seed, "person", p)) for p in range(cfg.people)]


def build_command(cfg: dict, out: str | Path) -> str:
    """The ``drapecell dataset build`` command line that writes a dataset of build config ``cfg``
    (a card records it, so the data behind a shipped model can be rebuilt)."""
    defaults = BuildConfig()
    fixed = {"train_moulds": list(defaults.train_moulds), "test_mould": defaults.test_mould, "voxel_m": defaults.voxel_m}
    for key, value in fixed.items():
        if (list(cfg[key]) if key == "train_moulds" else cfg[key]) != value:
            raise ValueError(f"`drapecell dataset build` has no option for {key} (config has {cfg[key]!r})")
    return (
        f"drapecell dataset build {out} --recordings-per-mould {cfg['recordings_per_mould']} "
        f"--heldout-recordings {cfg['heldout_recordings']} --frames {cfg['frames']} --points {cfg['points']} "
        f"--resolution-scale {cfg['resolution_scale']} --seed {cfg['seed']} --people {cfg.get('people', 0)}"
    )


def split_of(index: int, count: int) -> str:
    """70/20/10 by position in a shuffled order of ``count`` recordings (at least one train)."""
    n_train = max(1, round(0.7 * count))
    n_val = round(0.2 * count)
    return "train" if index < n_train else ("val" if index < n_train + n_val else "test")


def mould_cad_cloud(mesh, m: int, seed: int = 0) -> np.ndarray:
    """M × 6: the mould's surface, unoccluded, area-weighted samples then FPS (colour of the mould)."""
    rng = np.random.default_rng(seed)
    normals, area = mesh.face_normals()
    faces = rng.choice(len(mesh.faces), size=20 * m, p=area / area.sum())
    r1, r2 = np.sqrt(rng.random(len(faces))), rng.random(len(faces))
    tri = mesh.vertices[mesh.faces[faces]]
    pts = (1 - r1)[:, None] * tri[:, 0] + (r1 * (1 - r2))[:, None] * tri[:, 1] + (r1 * r2)[:, None] * tri[:, 2]
    pts = pts[farthest_point_sample(pts, m)]
    return np.concatenate([pts, np.tile([0.62, 0.6, 0.55], (m, 1))], axis=1).astype(np.float32)


def build_dataset(
    path: str | Path, cfg: BuildConfig = BuildConfig(), progress: Callable[[int, int, str], None] = lambda done, total, what: None
) -> BuildReport:
    """Generate, render, preprocess and write every recording; ``progress(done, total, what)`` per frame."""
    import time

    import h5py

    started = time.perf_counter()
    tools = default_tools()
    by_marker = {t.marker_id: t for t in tools.values()}
    plan = [(m, cfg.recordings_per_mould) for m in cfg.train_moulds] + [(cfg.test_mould, cfg.heldout_recordings)]
    people = build_people(cfg)
    total = sum(n for _, n in plan) * cfg.frames
    done, seen, identified, n_rec = 0, 0, 0, 0
    splits: Counter[str] = Counter()
    t_err, r_err = [], []
    with h5py.File(path, "w") as f:
        f.attrs.update(
            points=cfg.points,
            fps=30.0,
            split_rule=SPLIT_RULE,
            config=json.dumps(asdict(cfg)),
            train_moulds=json.dumps(list(cfg.train_moulds)),
            test_mould=cfg.test_mould,
        )
        if people:
            f.attrs["people"] = json.dumps([asdict(p) for p in people])
        for mould, count in plan:
            mesh = load_mould(mould)
            surface = Surface(mesh)
            renderer = demo_renderer(mesh, scale=cfg.resolution_scale, seed=cfg.seed)
            box = Box.around(mesh.vertices)
            g = f.create_group(f"moulds/{mould}")
            g["cad"] = mould_cad_cloud(mesh, cfg.points, cfg.seed)
            g["box"] = np.array([box.lo, box.hi])
            features = mould_features(mould)
            order = seeded(cfg.seed, mould, "split").permutation(count)
            for r in range(count):
                rng = seeded(cfg.seed, mould, r, "demonstration")
                # the camera's noise restarts per recording, so it does not depend on the ones before
                renderer.rng = seeded(cfg.seed, mould, r, "camera noise")
                feature = features[(r + int(rng.integers(len(features)))) % len(features)]
                person = people[r % len(people)] if people else None
                demo = plan_demonstration(mould, feature, surface, tools, rng, cfg.frames, person=person)
                clouds = np.zeros((cfg.frames, cfg.points, 6), np.float32)
                labels = np.zeros((cfg.frames, cfg.points), np.uint8)
                aruco = np.full((cfg.frames, 4, 4), np.nan)
                votes: Counter[str] = Counter()
                for i, frame in enumerate(record(demo, renderer)):
                    cloud, lab = renderer.cloud(frame, box)
                    clouds[i], labels[i] = sample_cloud(cloud, cfg.points, cfg.voxel_m, rng, lab)
                    for marker in detect_tools(frame.color, renderer.color_intrinsics, renderer.T_world_color, by_marker):
                        if marker.tool is None:
                            continue
                        votes[marker.tool] += 1
                        if marker.tool == demo.tool.name:
                            aruco[i] = marker.T_world_flange
                            dt, dr = pose_error(marker.T_world_flange, demo.T_world_flange[i])
                            t_err.append(dt)
                            r_err.append(dr)
                    seen += int(np.isfinite(aruco[i, 0, 0]))
                    done += 1
                    progress(done, total, f"{mould} recording {r + 1}/{count}")
                split = "heldout" if mould == cfg.test_mould else split_of(int(order[r]), count)
                splits[split] += 1
                tool = votes.most_common(1)[0][0] if votes else ""
                identified += int(tool == demo.tool.name)
                rg = f.create_group(f"recordings/{mould}_{r:03d}")
                rg.create_dataset("points", data=clouds, compression="gzip", compression_opts=4)
                rg.create_dataset("label", data=labels, compression="gzip")
                rg["T_world_flange"], rg["T_world_tcp"], rg["aruco_T_world_flange"] = demo.T_world_flange, demo.T_world_tcp, aruco
                rg["t"] = demo.t
                rg.attrs.update(
                    mould=mould,
                    tool=tool,
                    tool_truth=demo.tool.name,
                    face=demo.face,
                    feature=feature.id,
                    feature_kind=feature.kind,
                    split=split,
                    speed_m_s=demo.style.speed_m_s,
                    person=demo.style.person,
                    style=json.dumps(asdict(demo.style)),
                )
                n_rec += 1
    te, re_ = np.asarray(t_err) * 1000.0, np.degrees(np.asarray(r_err))
    stats = lambda a: {"median": float(np.median(a)), "p90": float(np.percentile(a, 90))} if len(a) else {}  # noqa: E731
    return BuildReport(
        str(path),
        n_rec,
        done,
        dict(splits),
        seen / max(done, 1),
        identified / max(n_rec, 1),
        stats(te),
        stats(re_),
        time.perf_counter() - started,
    )


@dataclass
class Recording:
    id: str
    mould: str
    tool: str
    tool_truth: str
    face: str
    feature_kind: str
    split: str
    points: np.ndarray  # T × M × 6
    label: np.ndarray  # T × M
    T_world_flange: np.ndarray  # T × 4 × 4


def load_recordings(path: str | Path, splits: tuple[str, ...] | None = None) -> list[Recording]:
    """Every recording (of ``splits``, if given) into memory: the dataset is small."""
    import h5py

    out = []
    with h5py.File(path, "r") as f:
        for rid, g in f["recordings"].items():
            a = g.attrs
            if splits is not None and a["split"] not in splits:
                continue
            out.append(
                Recording(
                    rid,
                    a["mould"],
                    a["tool"],
                    a["tool_truth"],
                    a["face"],
                    a["feature_kind"],
                    a["split"],
                    g["points"][()],
                    g["label"][()],
                    g["T_world_flange"][()],
                )
            )
    return out


def mould_clouds(path: str | Path) -> dict[str, np.ndarray]:
    import h5py

    with h5py.File(path, "r") as f:
        return {name: g["cad"][()] for name, g in f["moulds"].items()}
