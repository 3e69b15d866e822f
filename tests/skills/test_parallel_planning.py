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
    assert a.metrics["order"] == b.metrics["order"]
    assert a.metrics["human"] == b.metrics["human"]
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
