"""trajdb.cluster: the runners, Ctrl-C as a flag, scheduler names and a local cluster reached by its tcp address."""

import logging
import os
import signal
import threading
import time

import pytest

from trajdb import cluster
from trajdb.cluster import (ClusterError, check_scheduler, interrupt_flag, local_cluster, make_runner,
                            map_processes, quiet_dask_logs)


def _square(x):
    return x * x


def _fail(x):
    raise ArithmeticError(f"bad task {x}")


def _tasks(fn, xs):
    return [(("t", x), fn, (x,)) for x in xs]


def _collect(runner, tasks, stop=None):
    got = {}
    runner.run(tasks, lambda key, value: got.__setitem__(key, value), stop)
    return got


@pytest.mark.parametrize("scheduler", [None, "threads", "processes", "synchronous", "tcp://10.0.0.1:8786"])
def test_check_scheduler_accepts(scheduler):
    check_scheduler(scheduler)


def test_check_scheduler_names_the_field_and_the_choices():
    with pytest.raises(ValueError, match=r"^sweep.scheduler = 'thread'; allowed: 'threads', 'processes', "
                                         r"'synchronous', a dask.distributed address such as 'tcp://host:8786'"):
        check_scheduler("thread", field="sweep.scheduler")
    with pytest.raises(ValueError, match=r"^scheduler = 'gpu'"):
        make_runner("gpu")


@pytest.mark.parametrize("timeout", [0, -1.0])
def test_worker_timeout_must_be_positive(timeout):
    with pytest.raises(ValueError, match=rf"worker_timeout = {timeout!r} s must be > 0"):
        make_runner(None, worker_timeout=timeout)


def test_default_runners_need_no_dask():
    serial = make_runner("synchronous")
    assert serial.label == "synchronous"
    threads = make_runner(None, 3)
    assert threads.label == "threads" and threads.workers == 3
    assert make_runner("threads").workers == (os.cpu_count() or 1)


@pytest.mark.parametrize("scheduler", ["synchronous", "threads"])
def test_runners_hand_every_result_to_on_result(scheduler):
    runner = make_runner(scheduler, 2)
    assert _collect(runner, _tasks(_square, range(7))) == {("t", x): x * x for x in range(7)}
    assert _collect(runner, []) == {}
    runner.close()


@pytest.mark.parametrize("scheduler", ["synchronous", "threads"])
def test_a_task_error_is_raised_in_the_caller(scheduler):
    with pytest.raises(ArithmeticError, match="bad task 2"):
        _collect(make_runner(scheduler, 2), _tasks(_fail, [2]))


@pytest.mark.parametrize("scheduler", ["synchronous", "threads"])
def test_a_set_stop_flag_interrupts_before_the_tasks(scheduler):
    stop = threading.Event()
    stop.set()
    seen = []
    with pytest.raises(KeyboardInterrupt):
        make_runner(scheduler, 2).run(_tasks(_square, range(3)), lambda k, v: seen.append(k), stop)
    assert seen == []


def test_threads_stop_while_a_task_runs():
    stop = threading.Event()
    release = threading.Event()

    def slow(x):
        release.wait(10)
        return x

    threading.Timer(0.3, stop.set).start()
    t0 = time.monotonic()
    try:
        with pytest.raises(KeyboardInterrupt):
            make_runner(None, 1).run(_tasks(slow, range(3)), lambda k, v: None, stop)
        assert time.monotonic() - t0 < 5  # within a few polls, not after the running task
    finally:
        release.set()


@pytest.fixture
def sigint_default():
    """SIGINT with Python's own handler during the test (a test run started in the background has it ignored)."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


def test_interrupt_flag_turns_the_first_sigint_into_a_flag_and_restores_the_handler(sigint_default):
    with interrupt_flag() as flag:
        assert not flag.is_set()
        os.kill(os.getpid(), signal.SIGINT)
        deadline = time.monotonic() + 5
        while not flag.is_set() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert flag.is_set()
        with pytest.raises(KeyboardInterrupt):  # a second Ctrl-C interrupts at once
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(5)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_interrupt_flag_leaves_an_ignored_sigint_ignored():
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with interrupt_flag() as flag:
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.1)
            assert not flag.is_set()
    finally:
        signal.signal(signal.SIGINT, old)


def test_interrupt_flag_outside_the_main_thread_installs_nothing():
    before = signal.getsignal(signal.SIGINT)
    seen = {}

    def inside():
        with interrupt_flag() as flag:
            seen["handler"] = signal.getsignal(signal.SIGINT)
            seen["set"] = flag.is_set()

    t = threading.Thread(target=inside)
    t.start()
    t.join()
    assert seen == {"handler": before, "set": False}


def test_quiet_dask_logs_sets_the_distributed_loggers():
    logging.getLogger("distributed.test_child")
    try:
        quiet_dask_logs(logging.CRITICAL)
        assert logging.getLogger("distributed").level == logging.CRITICAL
        assert logging.getLogger("distributed.test_child").level == logging.CRITICAL
        assert logging.getLogger("trajdb").level != logging.CRITICAL
    finally:
        quiet_dask_logs(logging.ERROR)


def test_map_processes_keeps_the_order_and_counts_what_is_done():
    done = []
    assert map_processes(pow, [(2, 3), (3, 2), (5, 1)], 2, on_done=lambda: done.append(1)) == [8, 9, 5]
    assert len(done) == 3


def test_a_local_cluster_is_reached_by_its_tcp_address():
    with local_cluster(1) as (address, note):
        assert address.startswith("tcp://127.0.0.1:")
        assert note == "a LocalCluster of 1 worker processes reached by its tcp address, on this machine"
        runner = make_runner(address, worker_timeout=30)
        try:
            assert runner.label == address and runner.remote
            assert _collect(runner, _tasks(_square, range(5))) == {("t", x): x * x for x in range(5)}
            with pytest.raises(ArithmeticError, match="bad task 4"):  # (keys of its own: dask keeps results by key)
                _collect(runner, [("fail", _fail, (4,))])
        finally:
            runner.close()


def test_a_cluster_without_workers_is_reported_then_given_up(monkeypatch):
    monkeypatch.setattr(cluster, "NO_WORKER_NOTICE_S", 0.2)
    notes = []
    with local_cluster(0) as (address, _):
        runner = make_runner(address, worker_timeout=1.0, notify=notes.append)
        try:
            with pytest.raises(ClusterError, match=rf"^no workers at {address} for 1 s \(--worker-timeout\); "
                                                   r"2 tasks unfinished, finished results kept"):
                _collect(runner, _tasks(_square, range(2)))
        finally:
            runner.close()
    assert notes == [f"0 workers at {address}: waiting for one to join; giving up after 1 s (--worker-timeout)"]


def test_an_address_with_no_scheduler_is_one_value_error(monkeypatch):
    import distributed

    real = distributed.Client

    def quick(address, timeout):
        return real(address, timeout="1s")

    monkeypatch.setattr(distributed, "Client", quick)
    with pytest.raises(ValueError, match=r"^scheduler = 'tcp://127.0.0.1:9': cannot reach a dask.distributed "
                                         r"scheduler there \("):
        make_runner("tcp://127.0.0.1:9")
