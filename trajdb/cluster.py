"""Running many tasks: serially, on threads of this process, on a local dask cluster, or on a ``tcp://`` cluster.

One place for what every batch job (``trajdb build``, sweeps) needs from a
scheduler and must get right:

- **Interrupts.**  While tasks run, Ctrl-C (SIGINT), SIGTERM and SIGHUP only set a flag
  (:func:`interrupt_flag`); the wait loop sees it within a fraction of a
  second, cancels the outstanding tasks, closes the cluster and raises
  ``KeyboardInterrupt`` from one known place.  (A ``KeyboardInterrupt``
  raised inside dask's own event-loop code can hang the process or be
  swallowed; here it never is.)  A second signal interrupts at once.  A
  ``tcp://`` address that does not answer is reported after
  ``$TRAJDB_CONNECT_TIMEOUT`` seconds (20 by default).
- **Lost workers and schedulers.**  A ``tcp://`` cluster without workers is
  reported after a short wait ("0 workers at tcp://...: waiting") and, after
  ``worker_timeout`` seconds, the run stops with :class:`ClusterError`; a
  lost scheduler is a :class:`ClusterError` too, in one line.  Finished
  results have been handed to the caller's ``on_result`` already.
- **A quiet, private local cluster.**  The local dask cluster listens on the
  loopback interface only and starts no dashboard unless asked; dask's
  INFO/WARNING lines are silenced unless the caller wants them.
- **No cluster where none is needed.**  The default (``None`` or
  ``"threads"``) runs the tasks on plain daemon threads of this process
  (:class:`_Threads`): no dask import (~0.4 s), no scheduler to start and
  stop (~0.3 s), no event-loop threads competing with the caller's result
  handling; the same interrupt behaviour.  With ``dashboard=True`` it is an
  in-process dask cluster of threads, for the dashboard.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
import threading
import time
from typing import Callable

from trajdb.signals import TERMINATING, handling

__all__ = ["ClusterError", "interrupt_flag", "make_runner", "check_scheduler", "SCHEDULERS", "quiet_dask_logs",
           "local_cluster", "available_cores", "cap_processes"]

log = logging.getLogger(__name__)

#: Scheduler names besides a ``tcp://`` address or a ``distributed.Client``.
SCHEDULERS = ("threads", "processes", "synchronous")

#: Seconds between looks at the flag, the workers and the scheduler while waiting for tasks.
POLL_S = 0.25
#: Seconds without a worker before saying so.
NO_WORKER_NOTICE_S = 5.0
#: Environment variable: seconds to wait for a ``tcp://`` scheduler to answer (default :data:`CONNECT_TIMEOUT_S`).
CONNECT_TIMEOUT_ENV = "TRAJDB_CONNECT_TIMEOUT"
CONNECT_TIMEOUT_S = 20.0

_flags: list[threading.Event] = []  # the interrupt flags now set up (innermost last)


class ClusterError(RuntimeError):
    """The cluster went away (no workers for too long, or the scheduler lost): reported in one line."""


@contextlib.contextmanager
def interrupt_flag():
    """While inside, SIGINT, SIGTERM and SIGHUP set the yielded :class:`threading.Event` instead of raising.

    A second signal raises ``KeyboardInterrupt`` at once.  Outside the main
    thread nothing is installed (the event is never set); a signal ignored on
    entry stays ignored (:func:`trajdb.signals.handling`).
    :func:`trajdb.signals.last_signal` says which signal came.
    """
    flag = threading.Event()

    def handler(signum, frame):
        if flag.is_set():
            raise KeyboardInterrupt
        flag.set()

    with handling(handler):
        _flags.append(flag)
        try:
            yield flag
        finally:
            _flags.remove(flag)


def quiet_dask_logs(level: int = logging.ERROR) -> None:
    """Set every ``distributed`` (and ``tornado``) logger to ``level``: no cluster start-up or shutdown chatter."""
    for name in ["distributed", "tornado", *logging.root.manager.loggerDict]:
        if name == "distributed" or name.startswith(("distributed.", "tornado")):
            logging.getLogger(name).setLevel(level)


def check_scheduler(scheduler, field: str = "scheduler") -> None:
    """``ValueError`` unless ``scheduler`` is None, a name of :data:`SCHEDULERS`, an address or a Client."""
    if isinstance(scheduler, str) and scheduler not in SCHEDULERS and "://" not in scheduler:
        raise ValueError(f"{field} = {scheduler!r}; allowed: 'threads', 'processes', 'synchronous', "
                         "a dask.distributed address such as 'tcp://host:8786', or a Client")


class _Serial:
    """Tasks one after another in this process (``scheduler="synchronous"``)."""

    label = "synchronous"

    def run(self, tasks, on_result, stop: threading.Event | None = None):
        for key, fn, args in tasks:
            if stop is not None and stop.is_set():
                raise KeyboardInterrupt
            on_result(key, fn(*args))

    def close(self):
        pass


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity where the system tells it), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def cap_processes(workers: int) -> int:
    """``workers`` local processes, at most :func:`available_cores` (a one-line warning when capped).

    Results do not depend on the number of workers (every run has its own
    seed), so capping changes only the wall time.
    """
    workers, cores = int(workers), available_cores()
    if workers > cores:
        log.warning("%d worker processes asked for, but this machine has %d core(s): using %d", workers, cores,
                    cores)
        return cores
    return workers


def _import_before_threads() -> None:
    """Where xarray is loaded, import what it imports lazily (dask) before tasks run on several threads:
    two threads making their first xarray objects at once can otherwise see a partially initialised
    ``dask`` module.  Without xarray nothing is imported (plain tasks start no dask)."""
    import importlib

    if "xarray" not in sys.modules:
        return
    for name in ("dask", "dask.array", "dask.base"):
        try:
            importlib.import_module(name)
        except ImportError:
            pass


class _Threads:
    """Tasks on ``workers`` daemon threads of this process (``scheduler=None`` or ``"threads"``), without dask.

    The tasks must release the GIL for the threads to run in parallel (the
    numba kernels do).  Results reach ``on_result`` in this (the calling)
    thread as they finish; a task's exception is raised here.  Ctrl-C (the
    ``stop`` flag) is seen within :data:`POLL_S`: the tasks not started are
    dropped and ``KeyboardInterrupt`` is raised at once; a task already
    running finishes in the background on its daemon thread (which does not
    keep the process alive) and its result is discarded.
    """

    label = "threads"

    def __init__(self, workers: int):
        self.workers = max(1, int(workers))

    def run(self, tasks, on_result, stop: threading.Event | None = None):
        import queue

        todo = queue.SimpleQueue()
        n = 0
        for task in tasks:
            todo.put(task)
            n += 1
        results = queue.SimpleQueue()
        cancel = threading.Event()

        def work():
            while not cancel.is_set():
                try:
                    key, fn, args = todo.get_nowait()
                except queue.Empty:
                    return
                try:
                    results.put((key, True, fn(*args)))
                except BaseException as exc:  # noqa: BLE001 - raised in the calling thread
                    results.put((key, False, exc))

        if min(self.workers, n) > 1:
            _import_before_threads()
        for i in range(min(self.workers, n)):
            threading.Thread(target=work, name=f"trajdb-worker-{i}", daemon=True).start()
        try:
            while n:
                if stop is not None and stop.is_set():
                    raise KeyboardInterrupt
                try:
                    key, ok, value = results.get(timeout=POLL_S)
                except queue.Empty:
                    continue
                n -= 1
                if not ok:
                    raise value
                on_result(key, value)
        finally:
            cancel.set()  # the threads take no new task

    def close(self):
        pass


def connect_timeout() -> float:
    """Seconds to wait for a ``tcp://`` scheduler to answer: ``$TRAJDB_CONNECT_TIMEOUT`` or :data:`CONNECT_TIMEOUT_S`."""
    text = os.environ.get(CONNECT_TIMEOUT_ENV, "").strip()
    if not text:
        return CONNECT_TIMEOUT_S
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0 < value < float("inf"):
        raise ValueError(f"{CONNECT_TIMEOUT_ENV} = {text!r}; allowed: a number of seconds > 0")
    return value


def _connect(client_class, address: str):
    """A ``client_class(address)`` connected within :func:`connect_timeout` seconds, else one ``ValueError``.

    The client is made on a daemon thread and waited for here, a poll at a
    time: an address that accepts connections but never answers (not a dask
    scheduler) is reported after the timeout, and Ctrl-C (or SIGTERM, SIGHUP
    under :func:`interrupt_flag`) ends the wait at once; the thread left
    waiting does not keep the process alive.
    """
    timeout = connect_timeout()
    made: dict = {}

    def make():
        try:
            made["client"] = client_class(address, timeout=f"{timeout}s")
        except BaseException as exc:  # noqa: BLE001 - reported in the calling thread
            made["error"] = exc

    thread = threading.Thread(target=make, name="trajdb-connect", daemon=True)
    thread.start()
    deadline = time.monotonic() + timeout
    while thread.is_alive() and time.monotonic() < deadline:
        if any(flag.is_set() for flag in _flags):
            raise KeyboardInterrupt
        thread.join(POLL_S)
    if "client" in made:
        return made["client"]
    exc = made.get("error")
    if exc is not None and not isinstance(exc, (OSError, TimeoutError)):
        raise exc
    check = "check the host, the port and that `dask scheduler` runs there"
    if exc is None:
        raise ValueError(f"scheduler = {address!r}: no answer from a dask.distributed scheduler there within "
                         f"{timeout:g} s (${CONNECT_TIMEOUT_ENV} sets the wait); {check}")
    raise ValueError(f"scheduler = {address!r}: cannot reach a dask.distributed scheduler there "
                     f"({type(exc).__name__}: {' '.join(str(exc).split())[:200]}); {check}")


class _Distributed:
    """dask.distributed: an in-process or local cluster, or an existing scheduler by address."""

    def __init__(self, scheduler, workers: int, *, worker_timeout: float | None = None, dashboard: bool = False,
                 notify: Callable[[str], None] | None = None, verbose: bool = False):
        from distributed import Client, LocalCluster

        if not verbose:
            quiet_dask_logs()
        self.worker_timeout = worker_timeout
        self.notify = notify or (lambda msg: print(f"trajdb: {msg}", file=sys.stderr, flush=True))
        self._own = []
        local = dict(dashboard_address="127.0.0.1:8787" if dashboard else None,
                     silence_logs=logging.ERROR if not verbose else logging.INFO,
                     # loopback only; no dashboard (the HTTP server of /health etc. on a free loopback port)
                     scheduler_kwargs={} if dashboard else {"dashboard": False, "dashboard_address": "127.0.0.1:0"})
        if scheduler is None or scheduler == "threads":
            cluster = LocalCluster(n_workers=1, threads_per_worker=workers, processes=False, **local)
            self.label = "threads"
        elif scheduler == "processes":
            cluster = LocalCluster(n_workers=cap_processes(workers), threads_per_worker=1, processes=True,
                                   host="127.0.0.1", **local)
            self.label = "processes"
        elif isinstance(scheduler, str):
            self.client = _connect(Client, scheduler)
            self._own.append(self.client)
            self.label = scheduler
            self.remote = True
            return
        else:  # a distributed.Client of the caller's
            self.client = scheduler
            self.label = "distributed cluster"
            self.remote = True
            return
        self.remote = False
        self._own.append(cluster)
        self.client = Client(cluster)
        self._own.insert(0, self.client)

    def _n_workers(self) -> int:
        try:
            return len(self.client.scheduler_info().get("workers", {}))
        except Exception:  # noqa: BLE001 - a client that lost its scheduler
            return 0

    def run(self, tasks, on_result, stop: threading.Event | None = None):
        from concurrent.futures import CancelledError

        from distributed import wait

        futures = {}
        for key, fn, args in tasks:
            name = "-".join(str(k) for k in (key if isinstance(key, tuple) else (key,)))
            futures[self.client.submit(fn, *args, key=f"trajdb-{name}", pure=False)] = key
        pending = set(futures)
        no_workers_since = None
        noticed = False
        try:
            while pending:
                if stop is not None and stop.is_set():
                    raise KeyboardInterrupt
                if self.client.status in ("closing", "closed", "failed"):
                    raise ClusterError(f"lost the dask scheduler at {self.label} ({len(pending)} tasks "
                                       f"unfinished; finished results kept)")
                try:
                    done, pending = wait(pending, timeout=POLL_S, return_when="FIRST_COMPLETED")
                except TimeoutError:
                    done = set()
                except CancelledError:  # FuturesCancelledError: "scheduler-connection-lost"
                    raise ClusterError(f"lost the dask scheduler at {self.label} ({len(pending)} tasks "
                                       f"unfinished; finished results kept)") from None
                for fut in done:
                    try:  # a result held by a worker that has gone since is computed again: wait for it later
                        result = fut.result(timeout=POLL_S)
                    except TimeoutError:
                        pending.add(fut)
                        continue
                    except CancelledError:
                        raise ClusterError(f"lost the dask scheduler at {self.label}: tasks were cancelled "
                                           f"({len(pending) + 1} unfinished; finished results kept)") from None
                    on_result(futures.pop(fut), result)
                    fut.release()
                if done or not pending or not self.remote:
                    no_workers_since, noticed = None, False
                    continue
                if self._n_workers() > 0:
                    no_workers_since, noticed = None, False
                    continue
                now = time.monotonic()
                no_workers_since = no_workers_since or now
                if not noticed and now - no_workers_since >= NO_WORKER_NOTICE_S:
                    wait_s = ("" if self.worker_timeout is None
                              else f"; giving up after {self.worker_timeout:g} s (--worker-timeout)")
                    self.notify(f"0 workers at {self.label}: waiting for one to join{wait_s}")
                    noticed = True
                if self.worker_timeout is not None and now - no_workers_since >= self.worker_timeout:
                    raise ClusterError(f"no workers at {self.label} for {self.worker_timeout:g} s "
                                       f"(--worker-timeout); {len(pending)} tasks unfinished, finished results kept")
        finally:
            if pending:
                with contextlib.suppress(Exception):
                    self.client.cancel(list(pending))

    def close(self):
        for obj in self._own:  # the client, then the cluster it was connected to
            with contextlib.suppress(Exception):
                obj.close(timeout=10)


def make_runner(scheduler, workers: int | None = None, *, worker_timeout: float | None = None,
                dashboard: bool = False, notify=None, verbose: bool = False):
    """A task runner: ``run(tasks, on_result, stop)`` with ``tasks`` (key, fn, args) triples, and ``close()``.

    ``scheduler``: None or "threads" (``workers`` threads of this process, no
    dask; with ``dashboard=True`` an in-process dask cluster of threads),
    "processes" (a local dask cluster of ``workers`` processes),
    "synchronous" (no dask, one task after another), a ``tcp://`` address or
    a ``distributed.Client``.
    """
    check_scheduler(scheduler)
    if isinstance(scheduler, str) and "://" in scheduler:
        connect_timeout()  # a bad $TRAJDB_CONNECT_TIMEOUT is refused before dask is imported
    if worker_timeout is not None and not worker_timeout > 0:
        raise ValueError(f"worker_timeout = {worker_timeout!r} s must be > 0")
    if scheduler == "synchronous":
        return _Serial()
    if scheduler in (None, "threads") and not dashboard:
        return _Threads(int(workers or os.cpu_count() or 1))
    return _Distributed(scheduler, int(workers or os.cpu_count() or 1), worker_timeout=worker_timeout,
                        dashboard=dashboard, notify=notify, verbose=verbose)


@contextlib.contextmanager
def local_cluster(workers: int, verbose: bool = False):
    """A dask LocalCluster of ``workers`` one-thread processes on the loopback interface, no dashboard.

    Yields ``(address, note)``: its ``tcp://`` address (for :func:`make_runner`,
    so the tasks reach it as they would reach a remote cluster) and a line
    saying what it is, for the reports that quote its tasks/s.
    """
    from distributed import LocalCluster

    if not verbose:
        quiet_dask_logs()
    workers = cap_processes(workers)
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, silence_logs=logging.ERROR if not verbose else logging.INFO,
                      scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"}) as cl:
        yield cl.scheduler_address, (f"a LocalCluster of {int(workers)} worker processes reached by its tcp "
                                     f"address, on this machine")


# --------------------------------------------------------------------------
# Spawned process pools (runs over seeds and cases)
# --------------------------------------------------------------------------

def _pool_init(initializer, initargs):
    # Ctrl-C and a closed terminal reach the whole process group: the parent handles them (and ends the workers
    # with SIGTERM, which keeps its default action here)
    for s in TERMINATING:
        if s != signal.SIGTERM:
            signal.signal(s, signal.SIG_IGN)
    if initializer is not None:
        initializer(*initargs)


def map_processes(fn, arg_tuples, workers: int, *, initializer=None, initargs=(), on_done=None) -> list:
    """``[fn(*a) for a in arg_tuples]`` on ``workers`` spawned processes (at most the cores), in order.

    Ctrl-C, SIGTERM, SIGHUP: the workers ignore SIGINT and SIGHUP, the parent
    stops waiting within :data:`POLL_S`, terminates the workers and raises
    ``KeyboardInterrupt``; no worker tracebacks.  ``on_done()`` is called once per finished task
    (progress bars).  Spawned, so numba's threads are never forked; a script
    that uses it must guard its entry point with ``if __name__ == "__main__":``.
    """
    import concurrent.futures as cf
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    ex = cf.ProcessPoolExecutor(max_workers=cap_processes(workers), mp_context=ctx, initializer=_pool_init,
                                initargs=(initializer, initargs))
    clean = False
    try:
        with interrupt_flag() as stop:
            futures = [ex.submit(fn, *a) for a in arg_tuples]
            pending = set(futures)
            while pending:
                if stop.is_set():
                    raise KeyboardInterrupt
                done, pending = cf.wait(pending, timeout=POLL_S, return_when=cf.FIRST_COMPLETED)
                for f in done:
                    try:
                        f.result()  # a worker's exception, at once
                    except Exception:
                        if stop.is_set():  # workers ended by the same signal (SIGTERM to the whole job)
                            raise KeyboardInterrupt from None
                        raise
                    if on_done is not None:
                        on_done()
            clean = True
            return [f.result() for f in futures]
    finally:
        if clean:
            ex.shutdown(wait=True)
        else:
            procs = list(getattr(ex, "_processes", {}).values())
            ex.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                with contextlib.suppress(Exception):
                    p.terminate()
            for p in procs:
                with contextlib.suppress(Exception):
                    p.join(timeout=5)
