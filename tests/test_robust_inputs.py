"""Robust inputs: deeply nested setups, strings for numbers, implausible flow inputs, per-run files of a
sweep, and the number of worker processes."""

import concurrent.futures as cf
import logging
import os
from pathlib import Path

import pytest

import trajdb
from trajdb.setup import load_setup, parse_assignments

from .cli_helpers import one_line_error, run

ROOT = Path(__file__).resolve().parents[1]
DEPTH = 5000


# --------------------------------------------------------------------------
# A setup nested too deeply
# --------------------------------------------------------------------------

DEEP = {
    "array": "a = " + "[" * DEPTH + "]" * DEPTH + "\n",
    "inline_table": "a = " + "{b = " * DEPTH + "1" + "}" * DEPTH + "\n",
    "dotted_table": "[" + ".".join(["a"] * DEPTH) + "]\nx = 1\n",
}


@pytest.mark.parametrize("kind", sorted(DEEP))
def test_deeply_nested_setup_is_a_value_error_naming_the_file(tmp_path, kind):
    path = tmp_path / f"deep_{kind}.toml"
    path.write_text(DEEP[kind])
    with pytest.raises(ValueError, match="nested too deeply") as info:
        load_setup(path)
    assert str(path) in str(info.value)


def test_deeply_nested_setup_on_the_command_line_is_one_line_exit_2(tmp_path, capsys):
    path = tmp_path / "deep.toml"
    path.write_text(DEEP["dotted_table"])
    one_line_error(run(capsys, "saltation", "--config", str(path)), str(path), "nested too deeply")


# --------------------------------------------------------------------------
# A string where a number belongs
# --------------------------------------------------------------------------

def _table51_with(tmp_path, old, new):
    text = (ROOT / "pipelines" / "table51.toml").read_text()
    assert old in text
    path = tmp_path / "setup.toml"
    path.write_text(text.replace(old, new, 1))
    return path


def test_a_string_for_a_number_in_a_setup_is_refused(tmp_path):
    path = _table51_with(tmp_path, "ustar = 0.5 ", 'ustar = "0.5" ')
    with pytest.raises(ValueError, match=r"flow\.ustar must be a number .*got '0\.5'"):
        load_setup(path)


def test_a_number_from_the_command_line_is_still_a_number():
    setup = load_setup("table51", parse_assignments(["flow.ustar=0.6"]))
    assert setup.flow.ustar == 0.6
    with pytest.raises(ValueError, match=r"flow\.ustar must be a number .*got '0\.6'"):
        load_setup("table51", parse_assignments(['flow.ustar="0.6"']))  # a quoted TOML string stays a string


# --------------------------------------------------------------------------
# Plausible flow inputs of one trajectory
# --------------------------------------------------------------------------

POINT = dict(e1=1e-7, theta1=45.0, phi1=0.0, d=5e-4, ustar=0.5, z0=1e-3)


@pytest.mark.parametrize("name,value,fragment", [
    ("ustar", 1e6, "ustar = 1000000.0 is outside the allowed range [0, 10] m s-1"),
    ("z0", 10.0, "z0 = 10.0 is outside the allowed range (0, 0.1] m"),
    ("d", 0.5, "d = 0.5 is outside the allowed range [1e-06, 0.01] m"),
    ("d", 1e-9, "d = 1e-09 is outside the allowed range [1e-06, 0.01] m"),
])
def test_integrate_refuses_implausible_flow_inputs(name, value, fragment):
    with pytest.raises(ValueError) as info:
        trajdb.integrate(**{**POINT, name: value})
    assert fragment in str(info.value)


def test_integrate_command_refuses_implausible_ustar_and_z0(capsys):
    args = [a for k, v in POINT.items() for a in (f"--{k}", str(v))]
    args[args.index("--ustar") + 1] = "1e6"
    args[args.index("--z0") + 1] = "10"
    one_line_error(run(capsys, "integrate", *args), "ustar = 1000000.0", "[0, 10] m s-1")


# --------------------------------------------------------------------------
# Per-run files of a sweep
# --------------------------------------------------------------------------

def test_sweep_per_run_refuses_existing_case_files_before_any_work(tmp_path):
    from trajdb.studies.sweep import run_sweep

    out = tmp_path / "fig5_22.nc"
    existing = tmp_path / "fig5_22_case003.nc"
    existing.write_bytes(b"keep me")
    # the database does not exist: refusing before any work means it is never opened
    with pytest.raises(FileExistsError, match=r"fig5_22_case003\.nc.*--overwrite"):
        run_sweep("sweeps/fig5_22", out=out, per_run=True, database=tmp_path / "missing.nc", progress=False)
    assert existing.read_bytes() == b"keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig5_22_case003.nc"]


def test_sweep_command_per_run_refuses_existing_case_files(tmp_path, capsys):
    (tmp_path / "fig5_22_case000.nc").write_bytes(b"keep me")
    r = run(capsys, "sweep", "--config", "sweeps/fig5_22", "--out", str(tmp_path), "--per-run", "--quiet",
            "--database", str(tmp_path / "missing.nc"))
    one_line_error(r, "fig5_22_case000.nc", "--overwrite")
    assert (tmp_path / "fig5_22_case000.nc").read_bytes() == b"keep me"


# --------------------------------------------------------------------------
# Worker processes capped at the cores
# --------------------------------------------------------------------------

def _square(x):
    return x * x


class _RecordingPool(cf.ThreadPoolExecutor):
    """A stand-in for the process pool: records how many workers were asked for, runs on one thread."""

    asked: list = []

    def __init__(self, max_workers=None, mp_context=None, initializer=None, initargs=()):
        type(self).asked.append(max_workers)
        super().__init__(max_workers=1)


def test_worker_processes_are_capped_at_the_cores(monkeypatch, caplog):
    from trajdb.cluster import available_cores, map_processes

    monkeypatch.setattr(_RecordingPool, "asked", [])
    monkeypatch.setattr(cf, "ProcessPoolExecutor", _RecordingPool)
    n = available_cores()
    assert 1 <= n <= (os.cpu_count() or 1)
    args = [(i,) for i in range(n + 3)]
    with caplog.at_level(logging.WARNING, logger="trajdb.cluster"):
        assert map_processes(_square, args, 1000) == [i * i for i in range(n + 3)]
    assert _RecordingPool.asked == [n]
    msgs = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(msgs) == 1 and "1000" in msgs[0] and f"{n} core" in msgs[0] and "\n" not in msgs[0]
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="trajdb.cluster"):
        map_processes(_square, args[:1], 1)
    assert _RecordingPool.asked == [n, 1] and not caplog.records
