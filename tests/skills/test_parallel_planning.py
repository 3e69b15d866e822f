"""auto_drape fanned out: each feature planned apart (in worker processes), joined in order; the
plan is the same on one worker as on two (strokes, trajectories, coverage)."""

from __future__ import annotations

import numpy as np
import pytest

from drapecell.core.plan_parallel import fanning_out


def _same_plan(a, b) -> None:
    assert [s.label for s in a.strokes] == [s.label for s in b.strokes]
    for x, y in zip(a.strokes, b.strokes):
        assert x.feature_id == y.feature_id and x.face.spec.name == y.face.spec.name
        assert x.contact == y.contact
        for field in ("q", "dq", "ddq"):
            assert np.array_equal(getattr(x.trajectory, field), getattr(y.trajectory, field))
        assert np.array_equal(x.path.T, y.path.T)
        assert np.array_equal(x.planned_force_n, y.planned_force_n)
        assert x.depth_m == y.depth_m and x.clearance_m == y.clearance_m
    assert a.metrics.get("order") == b.metrics.get("order")
    assert a.metrics.get("human") == b.metrics.get("human")
    assert a.metrics["planned_coverage"] == b.metrics["planned_coverage"]


@pytest.mark.slow
def test_a_plan_on_two_worker_processes_and_on_a_two_worker_dask_cluster_is_the_plan_on_one(tmp_path):
    from helpers import context

    skills, recipe, ctx = context(tmp_path, "omega_stringer", "roller")
    with fanning_out(workers=1):
        serial = skills["auto_drape"].plan(ctx, recipe.step_params[0])
    assert len(serial.metrics["order"]) >= 2  # two features: the second is re-linked from the first's end
    with fanning_out(workers=2):
        parallel = skills["auto_drape"].plan(ctx, recipe.step_params[0])
    _same_plan(serial, parallel)
    # joined in order: each trajectory starts where the one before it ended
    for a, b in zip(parallel.trajectories, parallel.trajectories[1:]):
        assert np.allclose(a.q[-1], b.q[0], atol=1e-9)
    try:
        import distributed
    except ImportError:
        pytest.skip("the cluster extra (pip install drapecell[cluster]) is not installed: the Dask half is not run")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", scheduler_port=0, dashboard_address=None
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        with fanning_out(cluster=cluster.scheduler_address):
            on_cluster = skills["auto_drape"].plan(ctx, recipe.step_params[0])
    _same_plan(serial, on_cluster)


def test_a_cluster_address_that_is_not_one_is_named():
    from drapecell.core.errors import DrapecellError
    from drapecell.core.plan_parallel import cluster_address

    assert cluster_address("tcp://127.0.0.1:8786") == "tcp://127.0.0.1:8786"
    for bad in ("127.0.0.1:8786", "tcp://host", "http://h:1", "tcp://h:port"):
        with pytest.raises(DrapecellError, match="not a Dask scheduler address"):
            cluster_address(bad)


def test_a_cluster_address_where_no_scheduler_answers_is_one_line(monkeypatch):
    pytest.importorskip("distributed", reason="the cluster extra (pip install drapecell[cluster]) is not installed")
    import socket

    from drapecell.core import plan_parallel
    from drapecell.core.errors import DrapecellError

    with socket.socket() as s:  # a free loopback port, closed again: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(plan_parallel, "CLUSTER_CONNECT_S", 1.0)
    with pytest.raises(DrapecellError, match=rf"--cluster tcp://127.0.0.1:{port}: no Dask scheduler answers there"):
        plan_parallel._on_cluster(f"tcp://127.0.0.1:{port}", "recipe.yaml", None, ("m", "f"), [b""], None, lambda i, r: None)


def test_the_planner_plans_pieces_itself_while_its_workers_start(tmp_path):
    """Pieces are taken in order by whichever is free: here the planner takes them all before
    its one worker has loaded its scene (it cannot: the recipe is not there), and nothing is lost
    or planned twice; the worker ends with the plan."""
    from drapecell.core.plan_parallel import _shared_with_pool

    done_here, arrived = [], []
    _shared_with_pool(
        1, str(tmp_path / "absent.yaml"), ("m", "f"), [b"a", b"b", b"c"], None, done_here.append, lambda i, r: arrived.append(i)
    )
    assert done_here == [0, 1, 2] and arrived == []


def _short_omega(tmp_path):
    """The stamp skill's context on the middle 0.12 m of the omega stringer with the combined tool
    (the example recipe's cell), and its first flat flange."""
    from drapecell.api import Workspace
    from drapecell.core.geometry.mesh import Mesh, load_mesh, save_mesh
    from drapecell.core.planning import PlanScene, initial_joints
    from drapecell.core.recipe import load_recipe
    from helpers import MOULDS, ROOT, host

    full = load_mesh(MOULDS / "omega_stringer.ply")
    x = full.vertices[full.faces][:, :, 0]
    keep = ((x >= 0.24 - 1e-9) & (x <= 0.36 + 1e-9)).all(axis=1)
    used, faces = np.unique(full.faces[keep], return_inverse=True)
    save_mesh(Mesh(full.vertices[used], faces.reshape(-1, 3), "omega_short"), tmp_path / "omega_short.ply")
    text = (ROOT / "examples" / "recipes" / "omega_stringer_combined.yaml").read_text()
    path = tmp_path / "omega_short.yaml"
    path.write_text(text.replace("../moulds/omega_stringer.ply", str(tmp_path / "omega_short.ply")))
    recipe = load_recipe(path, host=host())
    ctx = PlanScene.of(recipe, host()).context(0, "arm", initial_joints(recipe))
    flange = next(f for f in Workspace.of(ctx, "stamp").features.all() if getattr(f, "kind", "") == "flat")
    return ctx, flange


@pytest.mark.slow
def test_a_stamp_areas_tiles_planned_in_pieces_on_two_workers_are_the_tiles_planned_on_one(tmp_path, monkeypatch):
    """The stamp's tiles are planned in pieces (one tile each here, so a flange has several),
    each from the area's start pose, and joined in order: on one worker and on two the same strokes."""
    from drapecell.skills import stamp

    monkeypatch.setattr(stamp, "TILES_PER_PIECE", 1)
    ctx, flange = _short_omega(tmp_path)
    params = stamp.StampParams(feature=flange.id)
    with fanning_out(workers=1):
        serial = stamp.StampSkill().plan(ctx, params)
    assert len(serial.strokes) >= 2, "one piece only: nothing was joined"
    with fanning_out(workers=2):
        parallel = stamp.StampSkill().plan(ctx, params)
    _same_plan(serial, parallel)
    for a, b in zip(parallel.trajectories, parallel.trajectories[1:]):  # joined: each starts where the last ended
        assert np.allclose(a.q[-1], b.q[0], atol=1e-9)


@pytest.mark.slow
def test_a_piece_whose_relink_is_blocked_is_planned_again_from_where_the_last_ended(tmp_path, monkeypatch):
    """When the free move from one piece's end to the next piece's first tile cannot be made, the
    next piece is planned again from that end: its strokes are then the tiles planned one after
    the other from there, as if never planned apart."""
    from drapecell.api import FreeMoveBlocked
    from drapecell.skills import stamp

    monkeypatch.setattr(stamp, "TILES_PER_PIECE", 1)
    ctx, flange = _short_omega(tmp_path)
    params = stamp.StampParams(feature=flange.id)
    blocked = []

    def blocking(ws, stroke, q_from):
        blocked.append((stroke.label, np.array(q_from)))
        raise FreeMoveBlocked(f"{stroke.label}: blocked by the test")

    monkeypatch.setattr(stamp, "relink", blocking)
    with fanning_out(workers=1):
        plan = stamp.StampSkill().plan(ctx, params)
    assert len(plan.strokes) >= 2 and len(blocked) == len(plan.strokes) - 1
    ws = plan.workspace
    lines, half_roll, _ = stamp.tile_lines(ws, plan.strokes[0].face, flange, params.overlap)
    # the second tile, planned from the first's end, one after the other (no piece, no relink)
    again, _ = stamp._press_tiles(
        ws,
        plan.strokes[0].face,
        flange,
        params,
        lines[1:2],
        1,
        len(lines),
        half_roll,
        plan.strokes[0].trajectory.q[-1],
        "stamp",
        True,
        False,
    )
    assert np.array_equal(blocked[0][1], plan.strokes[0].trajectory.q[-1])
    assert again[0].label == plan.strokes[1].label
    assert np.array_equal(again[0].trajectory.q, plan.strokes[1].trajectory.q)
    for a, b in zip(plan.trajectories, plan.trajectories[1:]):
        assert np.allclose(a.q[-1], b.q[0], atol=1e-9)
