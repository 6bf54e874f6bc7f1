"""Signals: interrupts never land inside compiled kernels, a silent tcp address times out, and SIGTERM / SIGHUP end
every long command as Ctrl-C does (message, parts kept, lock released, children ended, exit 128 + N)."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from trajdb import signals as tsignals
from trajdb.cluster import interrupt_flag, make_runner
from trajdb.io import to_toml

ROOT = Path(__file__).resolve().parents[1]


def _env(**extra):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    env.update(extra)
    return env


def _start(argv, cwd, **env):
    """``trajdb argv`` as a terminal or a batch scheduler starts it: SIGINT, SIGTERM, SIGHUP with their default
    actions (even if this test run was started with some of them ignored)."""
    def defaults():
        for s in tsignals.TERMINATING:
            signal.signal(s, signal.SIG_DFL)

    return subprocess.Popen([sys.executable, "-m", "trajdb.cli", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=cwd, env=_env(**env), preexec_fn=defaults,
                            start_new_session=True)  # its own process group: killed whole if it hangs


def _kill_group(proc):
    """SIGKILL to ``proc``'s process group: the command and every child it left behind."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)


def _signal_after(proc, signum, ready, timeout=30):
    """Send ``signum`` to a running ``proc`` once ``ready()`` (a number: that many seconds): (return code,
    stderr); fails if the command ended before or hung after."""
    if not callable(ready):
        delay = float(ready)
        t0 = time.monotonic()
        ready = lambda: time.monotonic() - t0 >= delay  # noqa: E731
    deadline = time.monotonic() + 300
    while not ready() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    if proc.poll() is not None:
        _, err = proc.communicate()
        pytest.fail(f"the command ended (code {proc.returncode}) before its signal: make it longer. {err[-500:]}")
    proc.send_signal(signum)
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        _kill_group(proc)
        proc.communicate()
        pytest.fail(f"hung for more than {timeout} s after {tsignals.signal_name(signum)}")
    return proc.returncode, err


def _ended_as_interrupted(returncode, err, signum):
    assert returncode == 128 + signum, (returncode, err)
    last = err.strip().splitlines()[-1]
    assert "Traceback" not in err, err
    assert last.startswith(f"trajdb: interrupted by {tsignals.signal_name(signum)}"), err
    return last


# --------------------------------------------------------------------------
# Deferred regions: no handler runs inside a kernel that takes a Generator
# --------------------------------------------------------------------------

STORM = """
import os, signal, sys, threading, time
import numpy as np
from trajdb.impact import DissipationUniform, EjectionSequential, ImpactModel
from trajdb.impact.kokrenno import SplashKokRenno2009
signal.signal(signal.SIGINT, signal.default_int_handler)  # as in an interactive run
rng = np.random.default_rng(0)
e = np.full(50, 1e-7)
ejection, splash = EjectionSequential(e_min=5e-9, e_min_units="J"), SplashKokRenno2009()
thesis = ImpactModel(DissipationUniform(0.2, 0.6), EjectionSequential(5e-9))  # dissipation, extraction, angles
calls = [lambda: ejection.eject_many(e, rng),
         lambda: splash.impact(e, np.full(50, 80.0), np.zeros(50), rng, d0=np.full(50, 2.5e-4)),
         lambda: thesis.impact(e, np.full(50, 80.0), np.zeros(50), rng)]
for call in calls:
    call()
stop, go = threading.Event(), threading.Event()
def send():  # SIGINT every 0.3 ms
    go.wait()
    while not stop.is_set():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.0003)
threading.Thread(target=send, daemon=True).start()
n = k = 0
t_end = time.monotonic() + float(sys.argv[1])
while True:
    try:
        go.set()
        if time.monotonic() > t_end:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            break
        for _ in range(20):
            calls[n % 3]()
            n += 1
    except KeyboardInterrupt:
        k += 1
stop.set()
print("calls", n, "interrupts", k, flush=True)
"""


def test_a_storm_of_interrupts_never_lands_inside_a_generator_kernel():
    # before: "SystemError: CPUDispatcher(<function extract ...>) returned a result with an exception set" (exit 1)
    # within a second, or a segmentation fault (exit 139)
    res = subprocess.run([sys.executable, "-c", STORM, "2.0"], capture_output=True, text=True, timeout=120,
                         env=_env())
    assert res.returncode == 0, (res.returncode, res.stderr[-2000:])
    assert "SystemError" not in res.stderr and "Fatal Python error" not in res.stderr, res.stderr[-2000:]
    words = res.stdout.split()
    assert words[0] == "calls" and int(words[1]) > 0 and int(words[3]) > 0, res.stdout  # interrupts did come


@pytest.fixture
def sigint_default():
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


def test_a_deferred_region_delivers_the_signal_after_its_end(sigint_default):
    # a foreign handler (Python's own KeyboardInterrupt): swapped for the region, restored, then called
    inside = []
    with pytest.raises(KeyboardInterrupt):
        with tsignals.deferred_signals():
            with tsignals.deferred_signals():  # regions nest
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)
                inside.append("not interrupted")
            inside.append("still deferred")
    assert inside == ["not interrupted", "still deferred"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    # a handler installed through trajdb.signals: left in place, it waits for the region itself
    seen = []
    with tsignals.handling(lambda s, f: seen.append(s), (signal.SIGTERM,)):
        with tsignals.deferred_signals():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)
            assert seen == []
        assert seen == [signal.SIGTERM] and tsignals.last_signal() == signal.SIGTERM


def test_a_decorated_function_runs_deferred_and_a_thread_is_left_alone(sigint_default):
    @tsignals.defers_signals
    def work():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
        return signal.getsignal(signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        work()
    got = {}
    t = threading.Thread(target=lambda: got.setdefault("h", tsignals.defers_signals(
        lambda: signal.getsignal(signal.SIGINT))()))
    t.start()
    t.join()
    assert got["h"] is signal.default_int_handler  # no handler swapped from another thread


def test_interrupt_flag_takes_sigterm_and_sighup_and_leaves_ignored_ones():
    old = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGHUP)}
    signal.signal(signal.SIGHUP, signal.SIG_IGN)  # as under nohup
    try:
        with interrupt_flag() as flag:
            assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)
            assert flag.is_set() and tsignals.last_signal() == signal.SIGTERM
            with pytest.raises(KeyboardInterrupt):  # a second one at once
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(5)
        assert signal.getsignal(signal.SIGTERM) == old[signal.SIGTERM]
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def test_an_interrupt_python_could_only_drop_is_delivered_again(sigint_default):
    # a Ctrl-C early in a command can land in a weakref or import-lock callback, where Python prints
    # "Exception ignored ... KeyboardInterrupt" and drops it; the command line raises the signal again
    import weakref

    from trajdb.cli import _redelivering

    seen, other = [], []
    tsignals.reset_last_signal()  # as the command line does at its start
    hook = sys.unraisablehook
    sys.unraisablehook = _redelivering(other.append)
    try:
        with tsignals.handling(lambda s, f: seen.append(s), (signal.SIGINT,)):
            class Thing:
                pass

            def callback(ref):
                raise KeyboardInterrupt

            thing = Thing()
            ref = weakref.ref(thing, callback)  # noqa: F841 - its callback runs when thing goes
            del thing
            time.sleep(0.05)
    finally:
        sys.unraisablehook = hook
    assert seen == [signal.SIGINT] and other == []


# --------------------------------------------------------------------------
# A tcp:// address that accepts connections but never answers
# --------------------------------------------------------------------------

@pytest.fixture
def silent_address():
    """A listening socket that accepts every connection and never says a word."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(16)
    accepted = []

    def accept():
        while True:
            try:
                accepted.append(server.accept()[0])
            except OSError:
                return

    threading.Thread(target=accept, daemon=True).start()
    yield f"tcp://127.0.0.1:{server.getsockname()[1]}"
    server.close()
    for c in accepted:
        c.close()


def _tiny_grid(tmp_path) -> Path:
    grid = tmp_path / "g.toml"
    grid.write_text(to_toml({"grid": {"name": "tiny", "e1": [1e-8, 1e-7], "theta1": [30.0], "phi1": [0.0],
                                      "d": [2e-4], "ustar": [0.4], "z0": [0.001]}}))
    return grid


def test_a_client_that_never_connects_is_given_up_after_the_timeout(monkeypatch):
    from trajdb import cluster

    class Silent:  # a Client stuck in its handshake
        def __init__(self, address, timeout):
            threading.Event().wait()

    monkeypatch.setenv("TRAJDB_CONNECT_TIMEOUT", "0.5")
    with pytest.raises(ValueError, match=r"^scheduler = 'tcp://10.0.0.1:8786': no answer from a dask.distributed "
                                         r"scheduler there within 0.5 s \(\$TRAJDB_CONNECT_TIMEOUT sets the wait\)"):
        cluster._connect(Silent, "tcp://10.0.0.1:8786")
    # under an interrupt flag (a build, a sweep), its signal ends the wait at once
    monkeypatch.setenv("TRAJDB_CONNECT_TIMEOUT", "600")
    with interrupt_flag() as flag:
        threading.Timer(0.3, flag.set).start()
        with pytest.raises(KeyboardInterrupt):
            cluster._connect(Silent, "tcp://10.0.0.1:8786")


@pytest.mark.slow  # starts dask in a subprocess
def test_a_silent_tcp_address_is_one_line_after_the_timeout(silent_address, tmp_path):
    # before: still waiting in distributed.Client() after 100 s, whatever its timeout
    proc = _start(["build", "--grid", str(_tiny_grid(tmp_path)), "--out", str(tmp_path / "X.nc"), "--scheduler",
                   silent_address, "--quiet"], tmp_path, TRAJDB_CONNECT_TIMEOUT="1")
    try:
        _, err = proc.communicate(timeout=90)
    except subprocess.TimeoutExpired:
        _kill_group(proc)
        proc.communicate()
        pytest.fail("build on a silent tcp:// address hung")
    assert proc.returncode == 2, err
    assert err.strip() == (f"trajdb: error: scheduler = {silent_address!r}: no answer from a dask.distributed "
                           "scheduler there within 1 s ($TRAJDB_CONNECT_TIMEOUT sets the wait); check the host, "
                           "the port and that `dask scheduler` runs there"), err
    assert not (tmp_path / "X.nc").exists()


@pytest.mark.parametrize("value", ["0", "-3", "soon", "inf"])
def test_a_bad_connect_timeout_is_refused(value, monkeypatch):
    monkeypatch.setenv("TRAJDB_CONNECT_TIMEOUT", value)
    with pytest.raises(ValueError, match=rf"^TRAJDB_CONNECT_TIMEOUT = '{value}'; allowed: a number of seconds > 0$"):
        make_runner("tcp://127.0.0.1:9")


@pytest.mark.slow  # a real signal to a real process
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_the_connect_ends_it_at_once(signum, silent_address, tmp_path):
    # before: the first Ctrl-C was swallowed by the waiting Client
    proc = _start(["build", "--grid", str(_tiny_grid(tmp_path)), "--out", str(tmp_path / "X.nc"), "--scheduler",
                   silent_address, "--quiet"], tmp_path, TRAJDB_CONNECT_TIMEOUT="300")
    returncode, err = _signal_after(proc, signum, 4.0, timeout=20)
    assert returncode == 128 + signum and "Traceback" not in err, (returncode, err)
    assert err.strip().splitlines()[-1].startswith("trajdb: interrupted"), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.toml"]  # no lock, no parts, no temporaries


# --------------------------------------------------------------------------
# SIGTERM and SIGHUP end the long commands as Ctrl-C does
# --------------------------------------------------------------------------

def _robust_grid(tmp_path) -> Path:
    from .test_robust_build import GRID

    grid = tmp_path / "g.toml"
    grid.write_text(to_toml({"grid": {k: (list(v) if isinstance(v, tuple) else v) for k, v in GRID.__dict__.items()}}))
    return grid


@pytest.mark.slow  # real signals to a real build, then its resumption
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_end_a_build_that_a_rerun_resumes(signum, tmp_path):
    # before: killed by the signal (exit -15 / -1), no message, the lock and a temporary left, no build_sessions
    import xarray as xr

    argv = ["build", "--grid", str(_robust_grid(tmp_path)), "--out", str(tmp_path / "X.nc"), "--method", "adaptive",
            "--quiet", "--workers", "2"]
    parts = tmp_path / "X.nc.parts"
    returncode, err = _signal_after(_start(argv, tmp_path), signum, lambda: any(parts.glob("part_*.npz")))
    last = _ended_as_interrupted(returncode, err, signum)
    kept = sorted(parts.glob("part_*.npz"))
    assert kept and f"{len(kept)} of 20 parts finished and kept in {parts}; run the same command again" in last, last
    assert sorted(p.name for p in tmp_path.iterdir()) == ["X.nc.parts", "g.toml"]  # no lock, no temporaries
    res = subprocess.run([sys.executable, "-m", "trajdb.cli", *argv], capture_output=True, text=True, timeout=300,
                         cwd=tmp_path, env=_env())
    assert res.returncode == 0, res.stderr
    with xr.open_dataset(tmp_path / "X.nc") as ds:
        assert int(ds.attrs["build_sessions"]) == 2, ds.attrs["build_sessions"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["X.nc", "g.toml"]


@pytest.mark.slow  # a real signal to a real sweep, then its resumption
def test_sigterm_ends_a_sweep_that_a_rerun_resumes(sim_database, tmp_path):
    # before: killed by SIGTERM (exit -15), no message
    out = tmp_path / "out"
    argv = ["sweep", "--config", "sweeps/fig5_22", "--set", "des.t_final=1.5", "--set", "des.t_transient=0.5",
            "--database", str(sim_database), "--out", str(out), "--quiet"]
    parts = out / "fig5_22.nc.parts"
    returncode, err = _signal_after(_start(argv, tmp_path), signal.SIGTERM,
                                    lambda: any(parts.glob("case*_seed*.nc")))
    last = _ended_as_interrupted(returncode, err, signal.SIGTERM)
    kept = sorted(parts.glob("case*_seed*.nc"))
    assert kept and f"{len(kept)} of 20 runs finished and kept in {parts}; run the same command again" in last, last
    assert sorted(p.name for p in out.iterdir()) == ["fig5_22.nc.parts"]
    assert not [p.name for p in parts.iterdir() if p.name.startswith(".")]  # no temporaries
    res = subprocess.run([sys.executable, "-m", "trajdb.cli", *argv], capture_output=True, text=True, timeout=600,
                         cwd=tmp_path, env=_env())
    assert res.returncode == 0, res.stderr
    assert f"{20 - len(kept)} runs computed" in res.stdout, res.stdout
    assert sorted(p.name for p in out.iterdir()) == ["fig5_22.nc"]


def _descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (from /proc)."""
    children: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(d.name))
    found, todo = set(), [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            if c not in found:
                found.add(c)
                todo.append(c)
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has ended (its parent has not reaped it yet)


@pytest.mark.slow  # spawns worker processes
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_sigterm_to_des_with_workers_ends_every_worker(sim_database, tmp_path):
    # before: the spawned workers outlived their parent (still alive a minute later)
    argv = ["des", "--database", str(sim_database), "--seeds", "40", "--workers", "2", "--set", "des.t_final=3",
            "--quiet"]
    proc = _start(argv, tmp_path)
    seen: set[int] = set()

    def workers_busy():
        seen.update(_descendants(proc.pid))
        busy = [p for p in seen if _alive(p) and "spawn_main" in Path(f"/proc/{p}/cmdline").read_text()]
        if len(busy) >= 2 and not hasattr(workers_busy, "since"):
            workers_busy.since = time.monotonic()
        return hasattr(workers_busy, "since") and time.monotonic() - workers_busy.since > 2.0

    try:
        returncode, err = _signal_after(proc, signal.SIGTERM, workers_busy)
        _ended_as_interrupted(returncode, err, signal.SIGTERM)
        assert seen
        deadline = time.monotonic() + 15
        while any(_alive(p) for p in seen) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not [p for p in seen if _alive(p)], "workers outlived their parent"
    finally:
        _kill_group(proc)  # whatever is left


@pytest.mark.slow  # a real signal to a real Algorithm 1 run
def test_sighup_ends_a_saltation_run_and_keeps_its_checkpoint(tmp_path):
    # before: killed by SIGHUP (exit -1), no message
    ckpt = tmp_path / "run.ckpt"
    argv = ["saltation", "--set", "time.t_final=60", "--checkpoint", str(ckpt), "--checkpoint-every", "1", "--quiet"]
    returncode, err = _signal_after(_start(argv, tmp_path), signal.SIGHUP, ckpt.exists)
    _ended_as_interrupted(returncode, err, signal.SIGHUP)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.ckpt"]  # kept; no temporaries
