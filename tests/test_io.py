"""trajdb.io: provenance, atomic writes that leave nothing behind, the output-path policy, TOML in and out."""

import json
import os
import re
import subprocess
import sys
import tomllib

import numpy as np
import pytest
import xarray as xr

from trajdb import io
from trajdb._version import __version__
from trajdb.io import (atomic_path, check_output_path, clean_stale_temps, output_error, prepare_parts_folder,
                       provenance_attrs, read_toml, to_toml, to_toml_line, write_netcdf, write_table, write_text)


def _dead_pid() -> int:
    """The id of a process that has exited."""
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_provenance_attrs_say_how_the_file_was_made():
    a = provenance_attrs("A title", {"seed": 7, "quick": True, "none": None, "arr": np.arange(2),
                                     "obj": {"x": 1}})
    assert a["title"] == "A title" and a["Conventions"] == "CF-1.11" and a["trajdb_version"] == __version__
    assert a["source"] == f"trajdb {__version__}" and a["history"].startswith(a["date_created"] + " created by: ")
    assert a["trajdb_git_commit"] == io.git_commit() != ""
    assert a["seed"] == 7 and a["quick"] == 1 and a["none"] == "none" and a["obj"] == "{'x': 1}"
    assert a["arr"].tolist() == [0, 1]


def test_write_text_replaces_atomically_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "sub" / "a.txt"
    assert write_text(target, "one") == target and target.read_text() == "one"
    write_text(target, "two")
    assert target.read_text() == "two"
    assert sorted(p.name for p in target.parent.iterdir()) == ["a.txt"]


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "a.txt"
    write_text(target, "old")

    def broken(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(io.os, "replace", broken)
    with pytest.raises(OSError, match=re.escape(f"cannot write {target}: No space left on device")):
        write_text(target, "new")
    with pytest.raises(OSError, match=re.escape(f"cannot write {tmp_path / 'd.nc'}: No space left on device")):
        write_netcdf(xr.Dataset({"v": ("x", [1.0])}), tmp_path / "d.nc", title="t")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


def test_write_netcdf_round_trip_with_provenance_and_no_fill_on_coordinates(tmp_path):
    ds = xr.Dataset({"v": (("x",), np.array([1.0, np.nan]), {"units": "m"})},
                    coords={"x": ("x", [0.5, 1.5], {"bounds": "x_bnds"})},
                    attrs={"flag": True, "note": "kept"})
    ds["x_bnds"] = (("x", "nv"), np.array([[0.0, 1.0], [1.0, 2.0]]))
    path = write_netcdf(ds, tmp_path / "out.nc", title="Test file", extra_attrs={"seed": 3})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.nc"]
    assert ds.attrs == {"flag": True, "note": "kept"}  # the caller's Dataset is not changed
    with xr.open_dataset(path) as back:
        assert back.attrs["title"] == "Test file" and back.attrs["seed"] == 3 and back.attrs["flag"] == 1
        assert back.attrs["note"] == "kept" and "trajdb_git_commit" in back.attrs
        np.testing.assert_array_equal(back.v.values, ds.v.values)
    import netCDF4

    with netCDF4.Dataset(path) as nc:
        assert "_FillValue" not in nc["x"].ncattrs() and "_FillValue" not in nc["x_bnds"].ncattrs()
        assert "_FillValue" in nc["v"].ncattrs()


def test_write_netcdf_failure_names_the_path_and_leaves_nothing(tmp_path):
    bad = xr.Dataset({"v": ("x", [1.0])})
    with pytest.raises(OSError, match=re.escape(f"cannot write {tmp_path / 'o.nc'}: ")):
        write_netcdf(bad, tmp_path / "o.nc", title="t", encoding={"v": {"zlib": True, "complevel": 99}})
    assert list(tmp_path.iterdir()) == []


def test_atomic_path_is_a_hidden_sibling_and_stale_ones_are_cleaned(tmp_path):
    target = tmp_path / "x.nc"
    stale = tmp_path / f".x.nc.tmp-{_dead_pid()}"
    stale.write_text("half")
    other = tmp_path / ".y.nc.tmp-1"
    other.write_text("not ours")
    tmp = atomic_path(target)
    assert tmp.name.startswith(".x.nc.tmp-") and tmp.name.endswith(f"-{os.getpid()}") and tmp.parent == tmp_path
    assert tmp.is_file() and not tmp.is_symlink() and tmp.stat().st_size == 0  # created, empty, for the caller
    assert not stale.exists() and other.exists()
    alive = tmp_path / f".x.nc.tmp-{os.getppid()}"  # a running process: kept
    alive.write_text("writing")
    assert clean_stale_temps(target) == [] and alive.exists()


def test_output_error_is_one_line():
    e = output_error("/x/y.nc", RuntimeError("NetCDF: HDF error\n  more"))
    assert str(e) == "cannot write /x/y.nc: NetCDF: HDF error more (disk full, or the folder not writable?)"
    assert str(output_error("p", PermissionError(13, "Permission denied"))) == "cannot write p: Permission denied"
    assert str(output_error("p", ValueError())) == "cannot write p: ValueError"


def test_check_output_path_policy(tmp_path):
    assert check_output_path(tmp_path / "new.nc") == tmp_path / "new.nc"
    with pytest.raises(ValueError, match=re.escape(f"--out {str(tmp_path)!r} is a directory; give a file name "
                                                   "ending in .nc")):
        check_output_path(tmp_path)
    with pytest.raises(ValueError, match=re.escape("--table 'a.txt': use a file name ending in .csv or .md")):
        check_output_path("a.txt", "--table", (".csv", ".md"))
    (tmp_path / "f").write_text("")
    with pytest.raises(ValueError, match=re.escape(f"{str(tmp_path / 'f')!r} is a file, not a folder")):
        check_output_path(tmp_path / "f" / "x.nc")
    (tmp_path / "old.nc").write_text("")
    with pytest.raises(FileExistsError, match="already exists; pass --overwrite to replace it"):
        check_output_path(tmp_path / "old.nc")
    assert check_output_path(tmp_path / "old.nc", overwrite=True) == tmp_path / "old.nc"


def test_write_table_writes_markdown_and_csv_with_provenance(tmp_path):
    md, csv_path = write_table(tmp_path / "t", "tab", "| a |\n", [{"a": 1, "b": 2.5}, {"a": 3, "b": 4}],
                               {"seed": 1, "title": "x"})
    assert md.read_text() == "| a |\n"
    assert csv_path.read_text().splitlines() == ["# seed: 1", "# title: x", "a,b", "1,2.5", "3,4"]
    assert sorted(p.name for p in (tmp_path / "t").iterdir()) == ["tab.csv", "tab.md"]


def test_prepare_parts_folder_creates_checks_and_refuses_mixing(tmp_path):
    parts = tmp_path / "X.nc.parts"
    prepare_parts_folder(parts, {"grid": [1, 2], "method": "adaptive"})
    assert json.loads((parts / "manifest.json").read_text()) == {"grid": [1, 2], "method": "adaptive"}
    prepare_parts_folder(parts, {"method": "adaptive", "grid": (1, 2)})  # the same manifest: accepted
    with pytest.raises(ValueError, match=re.escape("made with a different grid (differs in: method); refusing "
                                                   "to mix them. Resume with the same grid. Delete")):
        prepare_parts_folder(parts, {"grid": [1, 2], "method": "newmark"}, setup="grid",
                             hint="Resume with the same grid. ")
    other = tmp_path / "other"
    other.mkdir()
    with pytest.raises(FileExistsError, match="holds no manifest.json: it is not a trajdb parts folder"):
        prepare_parts_folder(other, {"a": 1})


def test_read_toml_errors_name_the_file(tmp_path):
    good = tmp_path / "g.toml"
    good.write_text("[a]\nb = 1\n")
    assert read_toml(good) == {"a": {"b": 1}}
    with pytest.raises(FileNotFoundError, match=re.escape(f"grid {str(tmp_path / 'no.toml')!r} does not exist")):
        read_toml(tmp_path / "no.toml", what="grid")
    bad = tmp_path / "bad.toml"
    bad.write_text("a = = 1\n")
    with pytest.raises(ValueError, match=re.escape(f"{bad}: ")):
        read_toml(bad)
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ValueError, match=re.escape(f"{binary}: not a text (TOML) file")):
        read_toml(binary)


def test_to_toml_round_trips_numpy_values_tuples_and_paths(tmp_path):
    doc = {"grid": {"e1": (1e-9, 1e-5), "n": np.int64(3), "x": np.float32(0.5), "flag": np.bool_(True),
                    "name": tmp_path / "a", "nested": {"v": np.array([1.0, 2.0])}}}
    back = tomllib.loads(to_toml(doc))
    assert back == {"grid": {"e1": [1e-9, 1e-5], "n": 3, "x": 0.5, "flag": True, "name": str(tmp_path / "a"),
                             "nested": {"v": [1.0, 2.0]}}}
    assert type(back["grid"]["n"]) is int
    with pytest.raises(ValueError, match=re.escape("cannot write None (NoneType) as a TOML value")):
        to_toml({"a": None})


def test_to_toml_line():
    assert to_toml_line("e_min", 1e-7, "J") == "e_min = 1e-07  # J"
    assert to_toml_line("name", "a b") == 'name = "a b"'
    assert to_toml_line("v", (1, 2.5)) == "v = [1, 2.5]"
    assert to_toml_line("a.b", True) == '"a.b" = true'
    assert tomllib.loads(to_toml_line("x", [np.float64(0.1), 2]))["x"] == [0.1, 2]
