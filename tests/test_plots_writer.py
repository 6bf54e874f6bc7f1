"""The figure writer (trajdb.reports.writer.save_figure): formats, provenance, atomic writes, PNG budget."""

import io
import json
import re

import numpy as np
import pytest
from matplotlib.figure import Figure

from trajdb.io import provenance_attrs
from trajdb.reports import writer

PROV = provenance_attrs("writer test", {"seed": 7, "database": "tiny.nc"})


def small_figure() -> Figure:
    fig = Figure(figsize=(3, 2))
    ax = fig.subplots()
    ax.plot([0, 1, 2], [1, 0, 1], "o-")
    ax.set_xlabel("x [m]")
    return fig


def noisy_figure() -> Figure:
    """A full-colour image that compresses badly: far over the PNG budget at 100 dpi (pixels drawn from
    8,192 random colours: ~1.4 MB as PNG; noise of 480,000 distinct colours would take Pillow's
    max-coverage quantizer ~15 s, an image no figure resembles)."""
    fig = Figure(figsize=(8, 6))
    ax = fig.add_axes((0, 0, 1, 1))
    rng = np.random.default_rng(0)
    colours = rng.random((8192, 3))
    ax.imshow(colours[rng.integers(0, 8192, (600, 800))], interpolation="nearest", aspect="auto")
    ax.set_axis_off()
    return fig


def leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if ".tmp" in p.name)


def test_png_metadata(tmp_path):
    from PIL import Image

    path = writer.save_figure(small_figure(), tmp_path / "a.png", title="Fig. A", provenance=PROV, dpi=50)
    assert path == tmp_path / "a.png"
    with Image.open(path) as im:
        assert im.format == "PNG" and im.size == (150, 100)
        info = im.info
    assert info["Title"] == "Fig. A"
    assert info["Software"] == PROV["source"]
    comment = json.loads(info["Comment"])
    assert comment["seed"] == "7" and comment["database"] == "tiny.nc"
    assert comment["trajdb_git_commit"] == str(PROV["trajdb_git_commit"])
    assert leftovers(tmp_path) == []


def test_pdf_metadata(tmp_path):
    path = writer.save_figure(small_figure(), tmp_path / "a.pdf", title="Fig. A", provenance=PROV)
    data = path.read_bytes()
    assert data[:5] == b"%PDF-"
    # the info dictionary is not compressed: its strings are in the file as written
    assert b"/Title (Fig. A)" in data
    assert f"/Creator ({PROV['source']})".encode() in data
    assert b"/Subject" in data and b"tiny.nc" in data
    assert leftovers(tmp_path) == []


def test_svg_metadata(tmp_path):
    path = writer.save_figure(small_figure(), tmp_path / "a.svg", title="Fig. A", provenance=PROV)
    text = path.read_text()
    assert text.lstrip().startswith("<?xml") and "<svg" in text
    assert "<dc:title>Fig. A</dc:title>" in text
    desc = re.search(r"<dc:description>(.*?)</dc:description>", text, re.S).group(1)
    assert json.loads(desc.replace("&quot;", '"'))["database"] == "tiny.nc"
    assert leftovers(tmp_path) == []


def test_format_argument_overrides_suffix_and_bad_format_raises(tmp_path):
    path = writer.save_figure(small_figure(), tmp_path / "figure", title="t", provenance=PROV, fmt="PDF")
    assert path.read_bytes()[:5] == b"%PDF-"
    with pytest.raises(ValueError, match="format"):
        writer.save_figure(small_figure(), tmp_path / "b.gif", title="t", provenance=PROV)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figure"]


def test_creates_missing_folder(tmp_path):
    path = writer.save_figure(small_figure(), tmp_path / "x" / "y" / "a.png", title="t", provenance=PROV)
    assert path.is_file()


def _failing_savefig(target, *args, **kwargs):
    """Write half a file where savefig was asked to, then fail as a full disk would."""
    if not hasattr(target, "write"):
        with open(target, "wb") as f:
            f.write(b"half a figure")
    else:
        target.write(b"half a figure")
    raise OSError(28, "No space left on device")


@pytest.mark.parametrize("fmt", ["png", "pdf", "svg"])
def test_failed_write_leaves_nothing(tmp_path, monkeypatch, fmt):
    fig = small_figure()
    monkeypatch.setattr(fig, "savefig", _failing_savefig)
    target = tmp_path / f"a.{fmt}"
    with pytest.raises(OSError, match="No space"):
        writer.save_figure(fig, target, title="t", provenance=PROV)
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []


def test_failed_write_keeps_the_previous_file(tmp_path, monkeypatch):
    target = writer.save_figure(small_figure(), tmp_path / "a.pdf", title="old", provenance=PROV)
    before = target.read_bytes()
    fig = small_figure()
    monkeypatch.setattr(fig, "savefig", _failing_savefig)
    with pytest.raises(OSError):
        writer.save_figure(fig, target, title="new", provenance=PROV)
    assert target.read_bytes() == before
    assert leftovers(tmp_path) == []


def _png_color_type(data: bytes) -> int:
    assert data[12:16] == b"IHDR"
    return data[25]  # 2: truecolour, 6: truecolour with alpha, 3: palette


def test_large_png_is_palette_encoded(tmp_path):
    from PIL import Image

    small = writer.save_figure(small_figure(), tmp_path / "small.png", title="s", provenance=PROV, dpi=50)
    assert _png_color_type(small.read_bytes()) in (2, 6)
    big = writer.save_figure(noisy_figure(), tmp_path / "big.png", title="Big", provenance=PROV, dpi=100)
    data = big.read_bytes()
    assert _png_color_type(data) == 3
    with Image.open(big) as im:
        assert im.mode == "P" and im.size == (800, 600)
        assert len(im.getpalette()) // 3 <= 256
        info = im.info
    # the provenance survives the re-encoding
    assert info["Title"] == "Big" and info["Software"] == PROV["source"]
    assert json.loads(info["Comment"])["seed"] == "7"
    # and it is smaller than the full-colour image matplotlib writes
    buf = io.BytesIO()
    noisy_figure().savefig(buf, format="png", dpi=100)
    assert buf.tell() > writer.PNG_BUDGET and big.stat().st_size < buf.tell()
    assert leftovers(tmp_path) == []


def test_png_under_budget_is_written_by_matplotlib_as_is(tmp_path):
    from PIL import Image

    path = writer.save_figure(small_figure(), tmp_path / "a.png", title="t", provenance=PROV, dpi=50)
    assert path.stat().st_size <= writer.PNG_BUDGET
    with Image.open(path) as im:
        assert im.mode == "RGBA"


def test_validation_report_is_written_atomically_with_provenance(tmp_path):
    import xarray as xr
    from PIL import Image

    from trajdb.reports.validation import write_report
    from trajdb.validation import errors_csv, errors_markdown, summarize_errors

    rng = np.random.default_rng(1)
    n = 300
    ds = xr.Dataset({"e1": ("sample", 10 ** rng.uniform(-9, -6, n)), "d": ("sample", rng.uniform(2e-4, 1e-3, n)),
                     **{f"err_{k}": ("sample", 10 ** rng.uniform(-6, -2, n))
                        for k in ("e0", "t_impact", "hop_length", "theta0", "phi0")}},
                    attrs={"n": n, "database": "data/surrogate.nc"})
    md, csv, png = write_report(ds, tmp_path / "report")
    assert [p.name for p in (md, csv, png)] == ["lookup_validation.md", "lookup_validation.csv",
                                                 "lookup_validation.png"]
    rows = summarize_errors(ds)
    assert md.read_text().startswith("# Lookup accuracy: data/surrogate.nc\n\n300 random ejections")
    assert md.read_text().endswith(errors_markdown(rows))
    assert csv.read_text() == errors_csv(rows)
    info = Image.open(png).info
    assert info["Title"] == "Lookup accuracy: data/surrogate.nc"
    assert json.loads(info["Comment"])["database"] == "data/surrogate.nc"
    assert leftovers(tmp_path / "report") == []


def test_library_validation_does_not_import_plots():
    import subprocess
    import sys

    code = ("import sys, trajdb.validation; "
            "assert not any(m.startswith(('trajdb.plots', 'matplotlib')) for m in sys.modules), 'plots imported'")
    subprocess.run([sys.executable, "-c", code], check=True)
