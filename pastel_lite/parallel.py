"""Running the experiments' jobs in parallel: joblib calls, results as they finish, dask and ray clusters.

`as_finished(jobs, backend)` turns joblib calls into a generator of their results, each as soon as it
is ready, so a sweep saves every finished run; `cluster` connects to (or starts) the dask or ray
cluster a backend needs for one command.
"""

from __future__ import annotations

import contextlib
import itertools
from collections.abc import Callable, Iterable, Iterator
from typing import Any


def delayed_call(function: Callable, *args: Any) -> Any:
    """`joblib.delayed(function)(*args)`."""
    from joblib import delayed

    return delayed(function)(*args)


def as_finished(jobs: int | None = None, backend: Any = None) -> Callable[[Iterable], Iterator]:
    """Return `run(calls)`: a generator of the joblib `calls`' results, each as soon as it is ready.

    `backend` None (and `jobs` None) leaves the choice to joblib: its default (loky), or the
    enclosing `joblib.parallel_config`. Backends that cannot stream results (multiprocessing,
    ray) run the calls in chunks of two per worker, in order, so results still arrive while the
    sweep runs and a kill loses at most the chunk in flight.
    """
    from joblib import Parallel, parallel_config

    register_backend(backend)
    chosen = contextlib.nullcontext() if backend is None else parallel_config(backend=backend)
    with chosen:  # a backend name through parallel_config, which also knows "dask"
        try:
            return Parallel(n_jobs=jobs, return_as="generator_unordered")
        except ValueError as e:
            if "return_as" not in str(e):
                raise
        ordered = Parallel(n_jobs=jobs)

    def run(calls: Iterable) -> Iterator:
        calls = iter(calls)
        with ordered:  # one pool for every chunk
            size = 2 * max(1, ordered._effective_n_jobs())
            while chunk := list(itertools.islice(calls, size)):
                yield from ordered(chunk)

    return run


@contextlib.contextmanager
def cluster(backend: str | None, scheduler: str | None = None, jobs: int | None = None) -> Iterator[str]:
    """Connect to the cluster `backend` runs on for one command, or start a local one; yield what it is.

    dask: a `distributed.Client` of the scheduler at `scheduler` (e.g. "tcp://host:8786"), else of a
    `LocalCluster` of `jobs` single-threaded worker processes (all cores for None or -1). ray:
    `ray.init(address=scheduler)` (e.g. "auto" on a ray cluster's node), else a local ray with
    `jobs` CPUs. Other backends need no cluster (`scheduler` must be None).
    """
    if backend not in ("dask", "ray"):
        if scheduler:
            raise ValueError(f"a scheduler address needs backend dask or ray, got backend {backend!r}")
        yield backend or "joblib's default backend"
        return
    workers = jobs if jobs is not None and jobs > 0 else None
    if backend == "dask":
        from distributed import Client, LocalCluster

        if scheduler:
            with Client(scheduler) as client:
                yield f"dask scheduler {client.scheduler.address}"
            return
        with (
            LocalCluster(n_workers=workers, threads_per_worker=1, dashboard_address=":0") as local,
            Client(local) as client,
        ):
            yield f"a dask LocalCluster of {len(client.scheduler_info()['workers'])} workers"
        return
    import ray

    started = not ray.is_initialized()
    if started:
        ray.init(address=scheduler, num_cpus=None if scheduler else workers, log_to_driver=False)
    try:
        yield f"ray at {scheduler}" if scheduler else "a local ray instance"
    finally:
        if started:
            ray.shutdown()


def register_backend(backend: Any) -> None:
    """Make joblib know `backend` "ray" (registered on request) or "dask" (needs dask's distributed)."""
    if backend == "ray":
        try:
            from ray.util.joblib import register_ray
        except ImportError:
            raise ImportError("the ray backend needs ray (pip install 'pastel-lite[ray]')") from None
        register_ray()
    elif backend == "dask":
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise ImportError(
                "the dask backend needs dask's distributed scheduler installed "
                "(pip install 'pastel-lite[dask]')"
            ) from None
