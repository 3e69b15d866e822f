"""Planning fanned out: independent pieces of one plan on every core, or on a Dask cluster.

A planner hands :func:`map_units` a module-level function and one argument tuple per piece
(``auto_drape``: one feature each, planned from the step's start pose); the pieces run in this
process (one worker), in a pool of worker processes on this machine (``--workers``, all cores by
default), or on the workers of an existing Dask distributed cluster (``--cluster
tcp://HOST:PORT``). The results come back in the order of the pieces, so the plan that is made
of them is the same whichever way and on however many workers they ran.

What a piece shares with its plan — the recipe, the robot models and IK solvers, the mould and its
distance scene, the plugins' tools, the working faces — is not shipped but named (the plan file's
pickler, core/plan_file.py) and rebuilt once per worker from the recipe's path: a worker must see
the same recipe, mould and drapecell as the planner (a cluster's workers on a shared file system,
with the same drapecell installed). A cluster worker checks that (core/plan_hash.py) and a
mismatch is one line naming what differs.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import os
import pickle
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import DrapecellError

CLUSTER_CONNECT_S = 10.0  # how long to wait for the Dask scheduler to answer
PROCESS_START_METHOD = "spawn"  # a forked child would inherit open3d's and the BLAS's thread pools mid-use


@dataclass(frozen=True)
class Fanout:
    """Where the pieces of a plan run: ``workers`` processes here (1: in this process), or the
    Dask scheduler at ``cluster`` (its workers, however many it has)."""

    workers: int = 1
    cluster: str | None = None

    def describe(self) -> str:
        if self.cluster:
            return f"on the Dask cluster at {self.cluster}"
        return "in this process" if self.workers <= 1 else f"on {self.workers} worker processes"


def default_workers() -> int:
    """``$DRAPECELL_PLAN_WORKERS`` if set, else every core this process may run on."""
    env = os.environ.get("DRAPECELL_PLAN_WORKERS")
    if env:
        try:
            return max(int(env), 1)
        except ValueError:
            raise DrapecellError(f"DRAPECELL_PLAN_WORKERS={env!r}: not a whole number of worker processes") from None
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:  # not on Linux
        return max(os.cpu_count() or 1, 1)


def cluster_address(address: str) -> str:
    """``address`` if it is a Dask scheduler address (``tcp://HOST:PORT`` or ``tls://HOST:PORT``),
    else a DrapecellError naming it."""
    from urllib.parse import urlsplit

    try:
        parts = urlsplit(address)
        port = parts.port
    except ValueError:
        port = None
        parts = None
    if parts is None or parts.scheme not in ("tcp", "tls") or not parts.hostname or port is None or parts.path not in ("", "/"):
        raise DrapecellError(f"--cluster {address!r}: not a Dask scheduler address (tcp://HOST:PORT)")
    return address


def export(fanout: Fanout) -> None:
    """Tell planning child processes (`drapecell run` plans in one) the fan-out, through their environment."""
    os.environ["DRAPECELL_PLAN_WORKERS"] = str(fanout.workers)
    if fanout.cluster:
        os.environ["DRAPECELL_PLAN_CLUSTER"] = fanout.cluster
    else:
        os.environ.pop("DRAPECELL_PLAN_CLUSTER", None)


_fanout: Fanout | None = None


def current() -> Fanout:
    """The fan-out in force: the innermost :func:`fanning_out`, else ``$DRAPECELL_PLAN_CLUSTER`` /
    ``$DRAPECELL_PLAN_WORKERS`` (how `drapecell run`'s planning child is told), else all cores."""
    if _fanout is not None:
        return _fanout
    return Fanout(default_workers(), os.environ.get("DRAPECELL_PLAN_CLUSTER") or None)


@contextlib.contextmanager
def fanning_out(workers: int | None = None, cluster: str | None = None) -> Iterator[Fanout]:
    """Plan with ``workers`` processes (None: :func:`default_workers`) or on ``cluster`` while the block runs."""
    global _fanout
    previous = _fanout
    _fanout = Fanout(default_workers() if workers is None else max(int(workers), 1), cluster or None)
    try:
        yield _fanout
    finally:
        _fanout = previous


# --- what travels: named shared objects, copied data ----------------------------------------------
class _HostStandIn:
    """The scene's plugin host when the planner has none at hand (a PlanContext carries no host)."""


def scene_of(ctx) -> Any:
    """The PlanScene a plan context's shared objects belong to (for naming them in a pickle)."""
    from .planning import PlanScene

    return PlanScene(ctx.recipe, _HostStandIn(), ctx.robot, ctx.mould, ctx.tools, ctx.selectors, ctx.material)


def _pickler_types():
    from .contact.force import PlannedTouch
    from .contact.strokes import Face
    from .plan_file import _Pickler, _Unpickler

    class Pickler(_Pickler):
        """The plan file's naming, working faces by their tool kind, and strokes' planned contact kept."""

        def persistent_id(self, obj: Any):
            if isinstance(obj, Face):
                return ("face", obj.spec.kind)
            if isinstance(obj, PlannedTouch):  # a worker's strokes bring their planned contact with them
                return None
            return super().persistent_id(obj)

    class Unpickler(_Unpickler):
        def __init__(self, file, scene, faces: Callable[[str], Any] | None) -> None:
            super().__init__(file, scene)
            self._faces = faces

        def persistent_load(self, pid):
            if pid[0] == "face":
                if self._faces is None:
                    raise pickle.UnpicklingError("a working face where none was expected")
                return self._faces(pid[1])
            return super().persistent_load(pid)

    return Pickler, Unpickler


def dumps(obj: Any, scene) -> bytes:
    Pickler, _ = _pickler_types()
    buffer = io.BytesIO()
    Pickler(buffer, scene).dump(obj)
    return buffer.getvalue()


def loads(data: bytes, scene, faces: Callable[[str], Any] | None = None) -> Any:
    _, Unpickler = _pickler_types()
    return Unpickler(io.BytesIO(data), scene, faces).load()


# --- in a worker ----------------------------------------------------------------------------------
_scenes: dict[str, Any] = {}
_cache: dict[Any, Any] = {}
_running = threading.local()  # ``piece``: this thread runs a piece for a planner (its own pieces run here, in order)


def worker_cache(key: Any, make: Callable[[], Any]) -> Any:
    """``make()`` once per worker process (and key): what a function run by :func:`map_units`
    reuses across its pieces (a workspace, the working faces)."""
    if key not in _cache:
        _cache[key] = make()
    return _cache[key]


_shared: list[tuple[Any, str, Any]] = []  # (plan context, name, value) of the plans in progress in this process


@contextlib.contextmanager
def sharing(ctx, name: str, value: Any) -> Iterator[None]:
    """While the block runs, :func:`shared` ``(ctx, name, …)`` in this process is ``value``: the
    planner's own workspace and faces, which the pieces it plans itself use as they are."""
    _shared.append((ctx, name, value))
    try:
        yield
    finally:
        _shared.pop()


def shared(ctx, name: str, make: Callable[[], Any]) -> Any:
    """What a piece of plan ``ctx`` shares with the rest of it under ``name``: the planner's
    (:func:`sharing`) in its own process, else ``make()`` once per worker and step (a worker's
    copy is built from the same recipe, so it gives the same figures)."""
    for c, n, value in reversed(_shared):
        if c is ctx and n == name:
            return value
    import numpy as np

    key = (name, id(ctx.recipe), ctx.step_index, tuple(np.asarray(ctx.q_start, dtype=float).tolist()))
    return worker_cache(key, make)


def _worker_scene(recipe_path: str, inputs: dict[str, str] | None) -> Any:
    from .planning import PlanScene
    from .plan_hash import plan_inputs, what_changed
    from .recipe import load_recipe
    from .runtime import plugin_host_for

    if recipe_path not in _scenes:
        host = plugin_host_for(Path(recipe_path))
        recipe = load_recipe(Path(recipe_path), host=host)
        if inputs is not None:
            changed = what_changed(inputs, plan_inputs(recipe, host))
            if changed:
                raise DrapecellError(
                    f"planning worker on {os.uname().nodename}: its {', '.join(changed)} differ from the planner's "
                    f"for {recipe_path} (workers need the same recipe, mould and drapecell)"
                )
        _scenes[recipe_path] = PlanScene.of(recipe, host)
    return _scenes[recipe_path]


def _run_piece(recipe_path: str, inputs: dict[str, str] | None, function: tuple[str, str], payload: bytes, features: bytes | None) -> bytes:
    """One piece in a worker: its arguments unpickled against the worker's scene, the result
    pickled back. ``features``: the planner's mould features (extracting them again in every
    worker would cost each as long as the planner spent on them)."""
    scene = _worker_scene(recipe_path, inputs)
    if features is not None and scene.mould is not None and scene.mould._features is None:
        scene.mould._features = loads(features, scene)
    fn = getattr(importlib.import_module(function[0]), function[1])
    ctx, args = loads(payload, scene)
    _running.piece = True
    try:
        return dumps(fn(ctx, *args), scene)
    finally:
        _running.piece = False


def _pool_init(parent: int) -> None:
    """A pool worker ends with the planner that started it (Linux: the kernel kills it when its
    parent dies), so an interrupted or killed plan leaves no worker computing on."""
    import signal

    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the pool's own shutdown ends it
        pass
    if os.getppid() != parent:  # the parent died before the line above took effect
        os._exit(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the planner's to handle: it ends the workers


# --- in the planner -------------------------------------------------------------------------------
def map_units(
    ctx,
    fn: Callable[..., Any],
    pieces: list[tuple],
    faces: Callable[[str], Any],
    *,
    on_start: Callable[[int], None] = lambda i: None,
    on_result: Callable[[int, Any, bool], None] = lambda i, result, remote: None,
    fanout: Fanout | None = None,
) -> list[Any]:
    """``[fn(ctx, *args) for args in pieces]``, run as :func:`current` says, in the pieces' order.

    ``fn`` must be a module-level function whose result depends on its arguments only (not on what
    ran before it in the same process), so the results are the same on one worker or many.
    ``faces(kind)``: the planner's working face of a tool kind, for the faces the results refer to.
    ``on_start(i)`` is called before piece ``i`` runs in this process; ``on_result(i, result,
    remote)`` as each result arrives (``remote``: it ran in another process), for progress.
    Called from a piece that runs in a worker (a feature's tiles within a feature), the pieces
    run in that worker, in order: the planner's fan-out already keeps every core busy.
    """
    fanout = Fanout(1) if getattr(_running, "piece", False) else (fanout or current())
    if not pieces:
        return []
    if fanout.cluster is None and (fanout.workers <= 1 or len(pieces) == 1):
        results = []
        for i, args in enumerate(pieces):
            on_start(i)
            results.append(fn(ctx, *args))
            on_result(i, results[-1], False)
        return results
    path = getattr(ctx.recipe, "path", None)
    if path is None:
        raise DrapecellError("planning in parallel needs the recipe's file (workers load it); this recipe has none")
    scene = scene_of(ctx)
    function = (fn.__module__, fn.__qualname__)
    payloads = [dumps((ctx, args), scene) for args in pieces]
    extracted = getattr(ctx.mould, "_features", None)
    features = None if extracted is None else dumps(extracted, scene)
    out: list[Any] = [None] * len(pieces)

    def arrived(i: int, data: bytes) -> None:
        out[i] = loads(data, scene, faces)
        on_result(i, out[i], True)

    def here(i: int) -> None:
        on_start(i)
        out[i] = fn(ctx, *pieces[i])
        on_result(i, out[i], False)

    if fanout.cluster is not None:
        _on_cluster(fanout.cluster, str(path), ctx, function, payloads, features, arrived)
    else:
        # this process is one of the workers: it plans pieces in order while the pool's workers
        # start (loading the scene costs each seconds), and they take the pieces left when ready
        _shared_with_pool(max(min(fanout.workers, len(pieces)) - 1, 1), str(path), function, payloads, features, here, arrived)
    return out


def _warm(recipe_path: str, features: bytes | None) -> None:
    """A pool worker loads its scene (and the planner's features) before it asks for a piece."""
    scene = _worker_scene(recipe_path, None)
    if features is not None and scene.mould is not None and scene.mould._features is None:
        scene.mould._features = loads(features, scene)


def _shared_with_pool(
    workers: int,
    path: str,
    function: tuple[str, str],
    payloads: list[bytes],
    features: bytes | None,
    here: Callable[[int], None],
    arrived: Callable[[int, bytes], None],
) -> None:
    """Pieces shared between this process (``here(i)``, in order) and ``workers`` pool processes,
    each of which takes the next piece not yet taken once it has loaded its scene and after each
    piece; ``arrived(i, result)`` for theirs, in this thread. Which process plans which piece
    depends on timing; the results do not."""
    import multiprocessing
    import queue
    import threading
    from concurrent.futures import ProcessPoolExecutor

    lock = threading.Lock()
    state = {"next": 0, "out": 0, "closed": False}
    results: queue.Queue = queue.Queue()

    def take(remote: bool = False) -> int | None:
        with lock:
            if state["closed"] or state["next"] >= len(payloads):
                return None
            state["next"] += 1
            state["out"] += int(remote)  # counted as taken, so this thread waits for it
            return state["next"] - 1

    def ready(done) -> None:  # in the pool's thread: a worker is free
        if done.cancelled() or done.exception() is not None:
            return  # a worker that cannot load the scene takes nothing: this process plans the rest
        i = take(remote=True)
        if i is None:
            return
        try:
            future = pool.submit(_run_piece, path, None, function, payloads[i], features)
        except RuntimeError as exc:  # the pool is shutting down (an interrupt): report, do not plan
            results.put((i, exc))
            return
        future.add_done_callback(lambda f, i=i: (results.put((i, f)), ready(f)))

    def collect(block: bool) -> None:
        while True:
            try:
                i, f = results.get(block=block, timeout=None)
            except queue.Empty:
                return
            with lock:
                state["out"] -= 1
            if isinstance(f, BaseException):
                raise f
            if f.exception() is not None:
                # a piece a worker could not plan (a plugin it cannot import, a worker that died)
                # is planned here: the same result, or the same error, as planning it in one process
                here(i)
            else:
                arrived(i, f.result())
            block = False

    context = multiprocessing.get_context(PROCESS_START_METHOD)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_pool_init, initargs=(os.getpid(),))
    try:
        for _ in range(workers):
            pool.submit(_warm, path, features).add_done_callback(ready)
        while (i := take()) is not None:
            here(i)
            collect(block=False)
        while True:
            with lock:
                outstanding = state["out"]
            if not outstanding:
                break
            collect(block=True)
    finally:
        # done, interrupted or failed: the workers end at once (one may still be loading its
        # scene, or computing a piece no longer wanted); nothing of theirs is kept
        with lock:
            state["closed"] = True
        for process in list(getattr(pool, "_processes", {}).values()):
            process.terminate()
        pool.shutdown(wait=True, cancel_futures=True)


def _on_cluster(
    address: str,
    path: str,
    ctx,
    function: tuple[str, str],
    payloads: list[bytes],
    features: bytes | None,
    arrived: Callable[[int, bytes], None],
) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise DrapecellError(
            f"--cluster {address}: planning on a Dask cluster needs the 'distributed' package (pip install drapecell[cluster])"
        ) from None
    from .plan_hash import plan_inputs
    from .runtime import plugin_host_for

    try:
        client = Client(address, timeout=CLUSTER_CONNECT_S, set_as_default=False)
    except OSError as exc:
        raise DrapecellError(f"--cluster {address}: no Dask scheduler answers there ({exc})") from None
    futures: list = []
    try:
        inputs = plan_inputs(ctx.recipe, plugin_host_for(Path(path)))
        futures = [client.submit(_run_piece, path, inputs, function, p, features, pure=False) for p in payloads]
        index = {f.key: i for i, f in enumerate(futures)}
        for future in as_completed(futures, loop=client.loop):
            arrived(index[future.key], future.result())
    except BaseException:
        client.cancel(futures)
        raise
    finally:
        client.close()
