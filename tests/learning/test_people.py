"""People: two laminators' recordings of one mould differ in the ways their habits say, measured on
the planned TCP motion (speed, pressing depth, edge direction, raster order and angle, pauses,
hesitation), and a person is the same whatever else a build holds."""

from __future__ import annotations

import json
from dataclasses import asdict, replace

import h5py
import numpy as np
import pytest
from drapecell.core.cli import app
from drapecell.core.learning.dataset import BuildConfig, build_dataset, build_people, seeded
from drapecell.core.learning.demos import FPS, Surface, default_tools, load_mould, mould_features, plan_demonstration
from drapecell.core.learning.people import Pause, Person, stroke_progress
from drapecell.core.learning.people_report import people_rows
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

FRAMES = 75  # 2.5 s: room for a hesitation and pauses in one stroke


@pytest.fixture(scope="module")
def tray():
    mesh = load_mould("tray")
    return Surface(mesh), mould_features("tray"), default_tools()


@pytest.fixture(scope="module")
def two_people():
    """A drawn person, steadied (no tremor or drift, so the habits can be read off the motion
    exactly), and a second one who differs from them in every habit."""
    a = Person.draw(0, np.random.default_rng(5))
    a = replace(
        a,
        tremor_m=0.0,
        wander_m=0.0,
        speed_m_s=0.06,
        speed_spread=0.03,
        press_m=0.0005,
        reverse_share=0.0,
        lane_order="side",
        raster_angle_rad=0.2,
        pause_rate_hz=0.0,
        hesitation_share=0.0,
    )
    b = replace(
        a,
        id=1,
        speed_m_s=0.12,
        press_m=0.0025,
        reverse_share=1.0,
        lane_order="centre-out",
        raster_angle_rad=1.4,
        pause_rate_hz=3.0,
        pause_s=0.2,
        hesitation_share=1.0,
        hesitation_m=0.008,
    )
    return a, b


def _contact(demo):
    """Frames pressed on the surface (after the descent, before the lift)."""
    stroke_s = max(0.5, demo.t[-1] + 1 / FPS - demo.style.approach_s - demo.style.retract_s)
    return (demo.t >= demo.style.approach_s) & (demo.t < demo.style.approach_s + stroke_s)


def _plans(surface, features, tools, person, kind, n=6):
    feats = [f for f in features if f.kind == kind]
    return [
        plan_demonstration("tray", feats[i % len(feats)], surface, tools, np.random.default_rng(100 + i), FRAMES, 0.0, person)
        for i in range(n)
    ]


def test_speed_and_pressing_depth_follow_the_person(tray, two_people):
    surface, features, tools = tray
    for person in two_people:
        speeds, depths = [], []
        for demo in _plans(surface, features, tools, person, "outside"):
            on = _contact(demo)
            p = demo.T_world_tcp[on, :3, 3]
            travel = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
            speeds.append(travel / demo.style.moving_s(on.sum() / FPS))  # mean speed while moving
            closest, normal = surface.closest(p)
            depths.append(-np.median(np.einsum("ij,ij->i", p - closest, normal)))
        # the planned speed is the mean over the moving time; the person's spread is 3 %
        assert np.median(speeds) == pytest.approx(person.speed_m_s, rel=0.25), (person.id, speeds)
        assert np.median(depths) == pytest.approx(person.press_m, rel=0.25, abs=2e-4), (person.id, depths)
    a, b = two_people
    assert b.speed_m_s / a.speed_m_s == 2.0 and b.press_m / a.press_m == 5.0


def test_edge_direction_follows_the_person(tray, two_people):
    surface, features, tools = tray
    for person, sign in zip(two_people, (1.0, -1.0)):
        for demo in _plans(surface, features, tools, person, "outside"):
            p = demo.T_world_tcp[_contact(demo), :3, 3]
            line = demo.feature.points
            i = int(np.argmin(np.linalg.norm(line - p[0], axis=1)))
            tangent = line[(i + 1) % len(line)] - line[i]
            assert np.sign((p[-1] - p[0]) @ tangent) == sign, person.id


def test_area_raster_angle_and_lane_order_follow_the_person(tray, two_people):
    surface, features, tools = tray
    for person in two_people:
        for demo in _plans(surface, features, tools, person, "flat", n=3):
            p = demo.T_world_tcp[_contact(demo), :3, 3]
            centre = demo.feature.points[0]
            first_lane = p[: max(3, len(p) // 6)]
            d = first_lane[-1, :2] - first_lane[0, :2]
            angle = np.arctan2(d[1], d[0]) % np.pi
            off = (angle - person.raster_angle_rad + np.pi / 2) % np.pi - np.pi / 2
            assert abs(np.degrees(off)) < 10.0 + 8.0, (person.id, np.degrees(angle))  # ±10° spread, lane curvature on the surface
            normal = np.array([-np.sin(angle), np.cos(angle)])
            lane_offset = abs((first_lane[:, :2].mean(axis=0) - centre[:2]) @ normal)
            radius = 0.35 * np.sqrt(demo.feature.area_m2)
            if person.lane_order == "centre-out":
                assert lane_offset < 0.6 * 0.07, person.id  # the middle lane
            else:
                assert lane_offset > radius - 2 * 0.6 * 0.07, person.id  # a side lane


def _longest_still_run(p: np.ndarray) -> int:
    still = np.r_[False, np.linalg.norm(np.diff(p, axis=0), axis=1) < 1e-9, False]
    edges = np.flatnonzero(np.diff(still.astype(int)))
    return int(np.max(edges[1::2] - edges[::2])) if len(edges) else 0


def test_pauses_and_hesitation_follow_the_person(tray, two_people):
    surface, features, tools = tray
    a, b = two_people
    for person in two_people:
        for demo in _plans(surface, features, tools, person, "inside"):
            on = _contact(demo)
            p = demo.T_world_tcp[on, :3, 3]
            t = demo.t[on] - demo.style.approach_s
            from_start = np.linalg.norm(p - p[0], axis=1)
            middle = slice(len(p) // 4, 3 * len(p) // 4)
            if person is a:
                assert not demo.style.pauses and demo.style.hesitation_m == 0.0
                assert _longest_still_run(p[middle]) < 3  # keeps moving through the stroke
                assert np.all(np.diff(from_start[: len(p) // 2]) > -1e-6)  # straight off, no step back
                continue
            lead = demo.style.hesitation_s
            k = int(np.searchsorted(t, lead))
            assert demo.style.hesitation_m > 0 and k >= 3
            went = from_start[:k].max()
            assert went > 0.5 * b.hesitation_m and from_start[k] < 0.3 * went  # forward, then back near the start
            assert demo.style.pauses
            moving, before = demo.style.moving_s(on.sum() / FPS), 0.0
            for pause in demo.style.pauses:  # the tool stands still through every pause
                start = lead + pause.at * moving + before
                inside = (t > start + 1e-6) & (t < start + pause.seconds - 1e-6)
                assert inside.sum() >= 2 and np.ptp(p[inside], axis=0).max() < 1e-9, (pause, t)
                before += pause.seconds


@settings(max_examples=60, deadline=None)
@given(
    stroke_s=st.floats(0.5, 4.0),
    length=st.floats(0.01, 0.5),
    hesitate=st.booleans(),
    pauses=st.lists(st.tuples(st.floats(0.15, 0.85), st.floats(0.01, 0.3)), max_size=4),
)
def test_stroke_progress_runs_the_whole_stroke_and_holds_in_pauses(stroke_s, length, hesitate, pauses):
    total = sum(s for _, s in pauses)
    lead = 0.3 * stroke_s if hesitate else 0.0
    if total > 0.4 * (stroke_s - lead):
        return
    ps = tuple(Pause(a, s) for a, s in sorted(pauses))
    t = np.linspace(0.0, stroke_s, 400)
    s = stroke_progress(t, stroke_s, length, 0.005 if hesitate else 0.0, lead, ps)
    assert s[0] == 0.0 and s[-1] == pytest.approx(length)
    assert np.all(s >= 0.0) and np.all(s <= length + 1e-12)
    after = t >= lead
    assert np.all(np.diff(s[after]) >= -1e-12)  # after the hesitation it never goes back
    moving, before = stroke_s - lead - total, 0.0
    for p in ps:  # still through every pause (which starts later by the pauses before it)
        start = lead + p.at * moving + before
        inside = (t > start + 1e-9) & (t < start + p.seconds - 1e-9)
        if inside.sum() > 1:
            assert np.ptp(s[inside]) < 1e-12
        before += p.seconds


def test_a_person_is_the_same_whatever_the_build():
    few, many = build_people(BuildConfig(people=2, seed=4)), build_people(BuildConfig(people=7, seed=4))
    assert few == many[:2] and len({p.speed_m_s for p in many}) == 7
    assert build_people(BuildConfig(people=2, seed=5)) != few
    assert few[0] == Person.draw(0, seeded(4, "person", 0))


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    cfg = BuildConfig(
        train_moulds=("tray",),
        test_mould="dome",
        recordings_per_mould=3,
        heldout_recordings=2,
        frames=6,
        points=64,
        resolution_scale=0.4,
        people=2,
    )
    path = tmp_path_factory.mktemp("people") / "people.h5"
    build_dataset(path, cfg)
    return path, cfg


def test_the_build_records_who_made_each_recording(built):
    path, cfg = built
    with h5py.File(path, "r") as f:
        people = json.loads(f.attrs["people"])
        assert [p["id"] for p in people] == [0, 1] and people[0] == json.loads(json.dumps(asdict(build_people(cfg)[0])))
        for rid, g in f["recordings"].items():
            r = int(rid.rsplit("_", 1)[1])
            style = json.loads(g.attrs["style"])
            assert g.attrs["person"] == style["person"] == r % 2, rid
            assert style["speed_m_s"] == pytest.approx(g.attrs["speed_m_s"])
            assert style["lane_order"] == people[r % 2]["lane_order"]


def test_the_people_report_reads_each_person_back(built):
    path, cfg = built
    rows = people_rows(path)
    assert [r.person for r in rows] == [0, 1] and [r.recordings for r in rows] == [3, 2]  # tray 0, 1, 2 and dome 0, 1
    assert rows[0].moulds == ["dome", "tray"] and rows[1].moulds == ["dome", "tray"]
    with h5py.File(path, "r") as f:
        mine = [json.loads(g.attrs["style"]) for g in f["recordings"].values() if g.attrs["person"] == 1]
    assert rows[1].speed_m_s == pytest.approx(np.mean([s["speed_m_s"] for s in mine]))
    result = CliRunner().invoke(app, ["dataset", "people", str(path)])
    assert result.exit_code == 0 and len(result.output.splitlines()) == 4, result.output  # header, rule, two people
    bad = CliRunner().invoke(app, ["dataset", "people", str(path.with_suffix(".missing"))])
    assert bad.exit_code == 2 and "no such dataset file" in bad.output and "Traceback" not in bad.output
