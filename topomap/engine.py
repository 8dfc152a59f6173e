"""Where a build's parallel work runs: threads of this process, or the workers of a Dask cluster.

An :class:`Engine` maps a function over a list of items and returns the results in item order,
whatever order they finished in; that order is what keeps a map the same, byte for byte,
however many workers built it. Two engines:

* :class:`LocalEngine` -- a thread pool in this process (NumPy and OpenCV release the GIL in
  their loops): what every stage does when it is given no engine.
* :class:`DaskEngine` -- the workers of a ``dask.distributed`` cluster (:func:`dask_engine`
  starts a ``LocalCluster`` of single-threaded worker processes on this machine, or connects
  to a running scheduler). Items and ``shared`` arguments are sent to the workers once
  (``Client.scatter``); a function must be a module-level one (workers import it by name),
  and every random stream it uses must come in with its item, never from the worker that
  happens to run it.

The stages that take an ``engine`` (feature extraction, the descent of descriptors through
the vocabulary tree, frame-local signatures, the per-region vocabularies) keep their own
thread pools when it is None or a :class:`LocalEngine`, and send chunks of frames, of
descriptors, or one region per task to a :class:`DaskEngine`.

dask is an optional dependency (``pip install "topomap[distributed]"``); this module imports
it only when a :class:`DaskEngine` is made.

Examples
--------
>>> engine = LocalEngine(threads=2)
>>> engine.map(pow, [1, 2, 3], shared={"exp": 2})
[1, 4, 9]
>>> engine.distributed, engine.workers
(False, 2)
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Iterable, Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import Any, ClassVar, TypeVar

from topomap.errors import InputError, TopomapError
from topomap.progress import progress

__all__ = [
    "INSTALL_HINT",
    "DaskEngine",
    "Engine",
    "LocalEngine",
    "dask_engine",
    "require_dask",
    "worker_versions",
]

R = TypeVar("R")

#: How to install the optional dependency of :class:`DaskEngine`.
INSTALL_HINT = "pip install 'dask[distributed]' (or pip install 'topomap[distributed]')"
#: Seconds to wait for a scheduler to answer.
CONNECT_TIMEOUT = 10.0
#: Seconds to wait for the workers of a local cluster to start.
START_TIMEOUT = 120.0
_SPAWN_ENV = "distributed.nanny.pre-spawn-environ"


class Engine:
    """Maps a function over items, results in item order (the base of both engines).

    Attributes
    ----------
    distributed : bool
        True when the work runs in other processes (items and results are pickled).
    """

    distributed: ClassVar[bool] = False

    @property
    def workers(self) -> int:
        """How many items run at once."""
        raise NotImplementedError

    def map(
        self,
        fn: Callable[..., R],
        items: Iterable[Any],
        *,
        shared: Mapping[str, Any] | None = None,
        desc: str = "",
        quiet: bool = True,
    ) -> list[R]:
        """``[fn(item, **shared) for item in items]``, run in parallel.

        Parameters
        ----------
        fn : callable
            Called as ``fn(item, **shared)``; a module-level function for a distributed
            engine.
        items : iterable
        shared : mapping of str to object, optional
            Keyword arguments every call gets (sent to each worker once).
        desc : str
            Progress bar label (no bar when empty or ``quiet``).
        quiet : bool

        Returns
        -------
        list
            The results in the order of ``items``.
        """
        raise NotImplementedError


class LocalEngine(Engine):
    """A thread pool of this process.

    Parameters
    ----------
    threads : int or None
        Threads (default: the CPU count); 1 runs the items one after the other.

    Examples
    --------
    >>> LocalEngine(threads=1).map(int, ["ff", "10"], shared={"base": 16})
    [255, 16]
    """

    def __init__(self, threads: int | None = None) -> None:
        n = threads if threads is not None else (os.cpu_count() or 1)
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise InputError(None, f"threads must be a whole number >= 1, got {threads!r}")
        self.threads = n

    @property
    def workers(self) -> int:
        return self.threads

    def map(
        self,
        fn: Callable[..., R],
        items: Iterable[Any],
        *,
        shared: Mapping[str, Any] | None = None,
        desc: str = "",
        quiet: bool = True,
    ) -> list[R]:
        todo = list(items)
        call = functools.partial(fn, **shared) if shared else fn
        quiet = quiet or not desc
        if self.threads <= 1 or len(todo) <= 1:
            return list(progress(map(call, todo), desc=desc, total=len(todo), quiet=quiet))
        with ThreadPoolExecutor(max_workers=min(self.threads, len(todo))) as pool:
            done = pool.map(call, todo)
            return list(progress(done, desc=desc, total=len(todo), quiet=quiet))


def require_dask() -> Any:
    """The ``distributed`` module, or a one-line :class:`~topomap.errors.TopomapError`
    saying how to install it.

    Examples
    --------
    >>> try:
    ...     distributed = require_dask()
    ... except TopomapError as exc:  # dask is not installed
    ...     assert "pip install" in str(exc)
    ... else:
    ...     assert hasattr(distributed, "Client")
    """
    try:
        import distributed
    except ImportError:
        raise TopomapError(f"a distributed build needs dask: {INSTALL_HINT}") from None
    return distributed


def worker_versions() -> dict[str, str]:
    """The versions a worker's results depend on: topomap, NumPy, OpenCV.

    A distributed build checks that every worker reports the client's. It also imports the
    build's modules (``topomap.mapping`` and the stages), so a worker that ran it is ready.

    Examples
    --------
    >>> sorted(worker_versions())
    ['numpy', 'opencv', 'topomap']
    """
    import importlib

    import cv2
    import numpy as np

    import topomap

    importlib.import_module("topomap.mapping")  # every stage a task may run
    return {"topomap": topomap.__version__, "numpy": np.__version__, "opencv": cv2.__version__}


class DaskEngine(Engine):
    """The workers of a ``dask.distributed`` cluster, through a connected client.

    Parameters
    ----------
    client : distributed.Client
        A connected client (:func:`dask_engine` makes one, or bring your own:
        ``DaskEngine(Client("tcp://scheduler:8786"))``). The engine never closes it.
    check_versions : bool
        Refuse workers whose topomap, NumPy or OpenCV version differs from this process's
        (their features or words could differ, and the map with them). The check also
        imports the build's modules on every worker, so the first tasks do not wait for it.
    """

    distributed: ClassVar[bool] = True

    def __init__(self, client: Any, *, check_versions: bool = True) -> None:
        self.client = client
        if check_versions:
            self._check_versions()

    def _check_versions(self) -> None:
        mine = worker_versions()
        for address, theirs in sorted(self.client.run(worker_versions).items()):
            for name, version in sorted(mine.items()):
                if theirs.get(name) != version:
                    raise InputError(
                        None,
                        f"Dask worker {address} has {name} {theirs.get(name)}, this process "
                        f"{version}: every worker needs the same versions as the client",
                    )

    @property
    def workers(self) -> int:
        """Worker threads of the cluster (at least 1)."""
        return max(1, sum(self.client.nthreads().values()))

    def map(
        self,
        fn: Callable[..., R],
        items: Iterable[Any],
        *,
        shared: Mapping[str, Any] | None = None,
        desc: str = "",
        quiet: bool = True,
    ) -> list[R]:
        distributed = require_dask()
        client = self.client
        todo = list(items)
        if not todo:
            return []
        # shared arguments go to every worker once; items to one worker each (the task
        # runs where its item is), so no large array travels inside the task graph
        kwargs = {
            k: client.scatter(v, broadcast=True, hash=False) for k, v in (shared or {}).items()
        }
        data = client.scatter(todo, hash=False)
        futures = client.map(fn, data, pure=False, **kwargs)
        try:
            done = distributed.as_completed(futures, loop=client.loop)
            for f in progress(done, desc=desc, total=len(futures), quiet=quiet or not desc):
                if f.status == "error":
                    f.result()  # raises the task's exception here
            return list(client.gather(futures))
        except distributed.KilledWorker as exc:
            name = getattr(fn, "__name__", "a task")
            raise TopomapError(
                f"the Dask workers running {name} died (out of memory?): {exc}"
            ) from None
        finally:
            client.cancel([*futures, *data, *kwargs.values()])


def _check_address(distributed: Any, address: str) -> None:
    """Refuse an address with no port before a client is made for it (ValueError)."""
    scheme, _ = distributed.comm.parse_address(address)
    distributed.comm.registry.get_backend(scheme)  # an unknown scheme
    if scheme in ("tcp", "tls", "ws", "wss"):
        distributed.comm.get_address_host_port(address)


@contextmanager
def dask_engine(
    workers: int | None = None,
    scheduler: str | None = None,
    *,
    processes: bool = True,
    timeout: float | None = None,
) -> Iterator[DaskEngine]:
    """A :class:`DaskEngine` on a new local cluster or a running scheduler, closed at exit.

    Parameters
    ----------
    workers : int or None
        Start a ``distributed.LocalCluster`` of this many single-threaded workers.
    scheduler : str or None
        Connect to the scheduler at this address instead (e.g. ``tcp://10.0.0.5:8786``);
        the cluster is left running.
    processes : bool
        Local workers are processes (True) or threads of this process (False).
    timeout : float or None
        Seconds to wait for the scheduler (default :data:`CONNECT_TIMEOUT`) or for the local
        cluster to start (default :data:`START_TIMEOUT`).

    Yields
    ------
    DaskEngine

    Raises
    ------
    InputError
        The scheduler cannot be reached (one line naming the address), or a worker runs
        other versions.
    TopomapError
        dask is not installed (how to install it).

    Examples
    --------
    Give exactly one of ``workers`` and ``scheduler``:

    >>> with dask_engine(workers=0) as engine:
    ...     pass
    Traceback (most recent call last):
    ...
    topomap.errors.InputError: workers must be a whole number >= 1, got 0
    """
    if (workers is None) == (scheduler is None):
        raise InputError(None, "give either a number of workers or a scheduler address")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)):
        raise InputError(None, f"workers must be a whole number >= 1, got {workers!r}")
    if workers is not None and workers < 1:
        raise InputError(None, f"workers must be a whole number >= 1, got {workers}")
    distributed = require_dask()
    import logging

    if scheduler is not None:
        wait = CONNECT_TIMEOUT if timeout is None else timeout
        try:
            _check_address(distributed, scheduler)
            client = distributed.Client(scheduler, timeout=wait, set_as_default=False)
        except (OSError, TimeoutError, ValueError, TypeError) as exc:
            detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise InputError(
                None, f"cannot reach the Dask scheduler at {scheduler} ({detail})"
            ) from None
        try:
            yield DaskEngine(client)
        finally:
            client.close()
        return
    import dask

    # The nanny's default MALLOC_TRIM_THRESHOLD_ of 64 KiB makes every large temporary array
    # a fresh mmap (glibc stops adapting its thresholds): the vocabulary descent ran about 3x
    # slower in a worker than in this process. Workers keep glibc's defaults, as this one.
    with dask.config.set({f"{_SPAWN_ENV}.MALLOC_TRIM_THRESHOLD_": None}):
        cluster = distributed.LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=processes,
            dashboard_address=None,
            # a task's error reaches the client, which reports it in one line
            silence_logs=logging.CRITICAL,
            timeout=START_TIMEOUT if timeout is None else timeout,
        )
    try:
        client = distributed.Client(cluster, set_as_default=False)
        try:
            yield DaskEngine(client)
        finally:
            client.close()
    finally:
        cluster.close()
