"""Every output path of every command is checked before any work; every sweep scheduler writes the same model
attributes."""

from __future__ import annotations

from pathlib import Path

import pytest

from trajdb.cli import main
from trajdb.paths import preset_path

QUICK_SALTATION = ["--config", "table51", "--set", "time.t_final=0.05", "--quiet"]


def _no_work(*args, **kwargs):
    raise AssertionError("work started before the output paths were checked")


def _one_line_error(capsys, rc, *fragments):
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("trajdb: error: ") and "Traceback" not in err, err
    for f in fragments:
        assert f in err, err
    return err


@pytest.fixture
def afile(tmp_path):
    """A plain file: a path below it cannot be made, whoever runs the test (root included)."""
    f = tmp_path / "afile"
    f.write_text("not a folder")
    return f


def _listing(folder: Path):
    return sorted(p.name for p in folder.rglob("*"))


# -- saltation: --checkpoint and --out ---------------------------------------------------------------------

@pytest.mark.parametrize("where", ["below_a_file", "not_writable"])
def test_saltation_checkpoint_in_an_unusable_folder_is_refused_before_the_run(where, tmp_path, afile, monkeypatch,
                                                                              capsys):
    import trajdb.io
    import trajdb.simulate.saltation.runner as runner

    monkeypatch.setattr(runner, "SaltationSimulation", _no_work)
    if where == "below_a_file":
        ck = afile / "sub" / "c.ckpt"
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ck = ro / "c.ckpt"
        real = trajdb.io.os.access
        monkeypatch.setattr(trajdb.io.os, "access",
                            lambda p, mode, **kw: False if Path(p) == ro else real(p, mode, **kw))
    before = _listing(tmp_path)
    rc = main(["saltation", *QUICK_SALTATION, "--checkpoint", str(ck), "--out", str(tmp_path / "good.nc")])
    _one_line_error(capsys, rc, "--checkpoint", str(ck))
    assert _listing(tmp_path) == before


def test_saltation_checkpoint_with_a_wrong_suffix_is_refused(tmp_path, monkeypatch, capsys):
    import trajdb.simulate.saltation.runner as runner

    monkeypatch.setattr(runner, "SaltationSimulation", _no_work)
    rc = main(["saltation", *QUICK_SALTATION, "--checkpoint", str(tmp_path / "c.nc")])
    _one_line_error(capsys, rc, "--checkpoint", ".ckpt")
    assert list(tmp_path.iterdir()) == []


def test_saltation_out_below_a_file_is_refused_before_the_run(tmp_path, afile, monkeypatch, capsys):
    import trajdb.simulate.saltation.runner as runner

    monkeypatch.setattr(runner, "SaltationSimulation", _no_work)
    out = afile / "sub" / "o.nc"
    rc = main(["saltation", *QUICK_SALTATION, "--out", str(out)])
    _one_line_error(capsys, rc, "--out", str(out), "not a folder")


def test_run_saltation_checks_its_paths_before_the_run(afile, monkeypatch):
    import trajdb.simulate.saltation.runner as runner

    monkeypatch.setattr(runner, "SaltationSimulation", _no_work)
    with pytest.raises(ValueError, match="checkpoint .*not a folder"):
        runner.run_saltation("table51", checkpoint=afile / "sub" / "c.ckpt", progress=False)
    with pytest.raises(ValueError, match="out .*not a folder"):
        runner.run_saltation("table51", out=afile / "sub" / "o.nc", progress=False)


# -- the other commands --------------------------------------------------------------------------------------

def test_des_genealogy_and_validate_sim_check_out_before_the_run(afile, monkeypatch, capsys):
    import trajdb.simulate
    import trajdb.simulate.validation

    monkeypatch.setattr(trajdb.simulate, "run_des", _no_work)
    monkeypatch.setattr(trajdb.simulate, "run_genealogy", _no_work)
    monkeypatch.setattr(trajdb.simulate.validation, "validation_path", _no_work)
    out = afile / "sub" / "o.nc"
    for argv in (["des", "--out", str(out)], ["genealogy", "--out", str(out)],
                 ["validate-sim", "des", "--out", str(out), "--quiet"]):
        rc = main(argv)
        _one_line_error(capsys, rc, "--out", str(out), "not a folder")


def test_sweep_out_folder_below_a_file_is_refused_before_the_run(afile, monkeypatch, capsys):
    import trajdb.studies.sweep as tsweep

    monkeypatch.setattr(tsweep, "make_runner", _no_work)
    monkeypatch.setattr(tsweep, "_sweep_model", _no_work)
    out = afile / "sub"
    rc = main(["sweep", "--config", "sweeps/fig5_22", "--out", str(out), "--quiet"])
    _one_line_error(capsys, rc, "--out", str(out), "not a folder")


def test_query_out_below_a_file_is_refused_before_the_lookup(tmp_path, afile, monkeypatch, capsys):
    import trajdb.surrogate

    monkeypatch.setattr(trajdb.surrogate, "TrajectoryLookup", _no_work)
    pts = tmp_path / "pts.csv"
    pts.write_text("e1,theta1,phi1,d,ustar,z0\n1e-7,45,30,5e-4,0.5,1e-3\n")
    out = afile / "sub" / "q.csv"
    rc = main(["query", "--database", str(tmp_path / "db.nc"), "--in", str(pts), "--out", str(out)])
    _one_line_error(capsys, rc, "--out", str(out), "not a folder")


def test_calibrate_impact_report_below_a_file_is_refused_before_the_fit(tmp_path, afile, monkeypatch, capsys):
    import trajdb.calibration

    monkeypatch.setattr(trajdb.calibration, "calibrate", _no_work)
    monkeypatch.setattr(trajdb.calibration, "load_impact_observations", _no_work)
    report = afile / "sub" / "r.md"
    rc = main(["calibrate-impact", "--out", str(tmp_path / "p.toml"), "--report", str(report)])
    _one_line_error(capsys, rc, "--report", str(report), "not a folder")
    assert list(tmp_path.iterdir()) == [afile]


def test_validate_out_dir_below_a_file_is_refused_before_the_lookup(tmp_path, afile, monkeypatch, capsys):
    import trajdb.surrogate

    monkeypatch.setattr(trajdb.surrogate, "TrajectoryLookup", _no_work)
    for out_dir in (afile, afile / "sub"):
        rc = main(["validate", "--database", str(tmp_path / "db.nc"), "--n", "5", "--out-dir", str(out_dir)])
        _one_line_error(capsys, rc, "--out-dir", str(out_dir))


def test_integrate_path_out_below_a_file_is_refused(afile, monkeypatch, capsys):
    import trajdb.trajectory

    monkeypatch.setattr(trajdb.trajectory, "integrate", _no_work)
    out = afile / "sub" / "p.nc"
    rc = main(["integrate", "--e1", "1e-7", "--theta1", "45", "--phi1", "30", "--d", "5e-4", "--ustar", "0.5",
               "--z0", "1e-3", "--path-out", str(out)])
    _one_line_error(capsys, rc, "--path-out", str(out), "not a folder")


def test_a_missing_folder_that_can_be_made_is_accepted(tmp_path):
    from trajdb.io import check_output_folder, check_output_path

    assert check_output_path(tmp_path / "new" / "deeper" / "o.nc", "--out") == tmp_path / "new" / "deeper" / "o.nc"
    assert check_output_folder(tmp_path / "new", "--out-dir") == tmp_path / "new"
    assert not (tmp_path / "new").exists()  # checked, nothing made


# -- sweeps: the model attributes whatever the scheduler -------------------------------------------------------

def _tiny_sweep(tmp_path) -> Path:
    base = preset_path("table53.toml")
    f = tmp_path / "tiny.toml"
    f.write_text(f'[sweep]\nname = "tiny"\nbase = {str(base)!r}\ndescription = "two quick DES cases"\n\n'
                 '[[case]]\nlabel = "u* = 0.5"\nset = {"flow.ustar" = 0.5}\n\n'
                 '[[case]]\nlabel = "u* = 0.6"\nset = {"flow.ustar" = 0.6}\n')
    return f


def test_every_sweep_scheduler_writes_the_model_attributes(tmp_path, sim_database):
    import xarray as xr

    from trajdb.studies.sweep import run_sweep

    sweep = _tiny_sweep(tmp_path)
    quick = {"des.t_final": 0.05, "des.t_transient": 0.02}
    keys = ("database", "lookup_accuracy", "trajectory_model")
    ref = run_sweep(sweep, overrides=quick, database=sim_database, progress=False).dataset
    assert all(k in ref.attrs for k in keys), sorted(ref.attrs)
    out = tmp_path / "threads.nc"
    res = run_sweep(sweep, overrides=quick, database=sim_database, progress=False, scheduler="threads", workers=1,
                    out=out).dataset
    assert {k: res.attrs.get(k) for k in keys} == {k: ref.attrs[k] for k in keys}
    with xr.open_dataset(out) as f:
        assert {k: f.attrs.get(k) for k in keys} == {k: ref.attrs[k] for k in keys}
