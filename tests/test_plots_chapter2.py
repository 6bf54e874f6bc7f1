"""Chapter 2 figures: every figure function draws from a tiny database, with labelled axes."""

import io
import json
import logging

import numpy as np
import pytest
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from PIL import Image

from trajdb.database import build_database, open_database
from trajdb.grid import GridSpec
from trajdb.plots import chapter2 as c2

TINY = GridSpec(e1=(1e-8, 1e-7, 1e-6), theta1=(20.0, 50.0, 80.0), phi1=(0.0, 90.0, 180.0),
                d=(3e-4, 6e-4), ustar=(0.3, 0.6), z0=(1e-3,), name="tiny")
#: One theta1 and phi1 value: too small for the contour maps.
THIN = GridSpec(e1=(1e-8, 1e-7), theta1=(45.0,), phi1=(0.0,), d=(5e-4,), ustar=(0.5,),
                z0=(1e-3,), name="thin")


@pytest.fixture(scope="module")
def tiny_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("db") / "tiny.nc"
    build_database(TINY, path, method="adaptive", scheduler="synchronous", progress=False)
    return path


@pytest.fixture(scope="module")
def tiny(tiny_path):
    with open_database(tiny_path) as ds:
        yield ds.load()


def png_bytes(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=40)
    return buf.getvalue()


def assert_image(fig: Figure, min_bytes: int = 3000):
    assert isinstance(fig, Figure)
    data = png_bytes(fig)
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > min_bytes


def data_axes(fig):
    """The axes that carry data (colour bars left out)."""
    return [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]


def labels(fig, which="x"):
    return {getattr(ax, f"get_{which}label")() for ax in data_axes(fig)} - {""}


def test_timestep_rule():
    fig = c2.fig_timestep_rule()
    assert_image(fig)
    assert labels(fig, "x") == {r"$e_1$ [J]"}
    assert labels(fig, "y") == {r"$d$ [mm]", r"$\Delta t$ [s]"}
    assert all(ax.get_xscale() == "log" for ax in data_axes(fig))


@pytest.mark.parametrize("scale", ["symlog", "linear"])
def test_trajectories(scale):
    fig = c2.fig_trajectories(5e-4, (0.3, 0.6), e1=(1e-8, 1e-7), theta1=(30.0, 60.0),
                              phi1=(0.0, 90.0), method="adaptive", scale=scale)
    assert_image(fig)
    axes = data_axes(fig)
    assert len(axes) == 4
    assert labels(fig, "x") == {r"$x$ [m]"}
    assert labels(fig, "y") == {r"$z$ [m]", r"$y$ [m] (impact)"}
    paths = [col for ax in axes for col in ax.collections if isinstance(col, LineCollection)]
    assert len(paths) == 2 and all(len(p.get_segments()) == 8 for p in paths)
    # every path starts at the origin and ends on the bed
    seg = paths[0].get_segments()
    assert all(np.allclose(s[0], 0.0) and abs(s[-1, 1]) < 1e-9 for s in seg)


@pytest.mark.parametrize("variable", ["hop_length", "z_max", "t_impact", "energy_gain"])
@pytest.mark.parametrize("vary", ["ustar", "d"])
def test_contours(tiny, variable, vary):
    fig = c2.fig_contours(tiny, variable, vary=vary, d=3e-4, ustar=0.3)
    assert_image(fig)
    axes = data_axes(fig)
    assert len(axes) == 2
    assert labels(fig, "x") == {r"$e_1$ [J]"}
    assert labels(fig, "y") == {r"$\theta_1$ [deg]"}
    assert all(ax.get_xscale() == "log" for ax in axes)
    colorbar = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
    assert len(colorbar) == 1 and "[" in colorbar[0].get_ylabel()


def test_contours_red_lines(tiny):
    """The 1 cm displacement line is drawn in red where the map crosses 1 cm."""
    fig = c2.fig_contours(tiny, "hop_length", vary="ustar", d=3e-4)
    reds = [col for ax in data_axes(fig) for col in ax.collections
            if np.allclose(np.atleast_2d(col.get_edgecolor())[:, :3], (1.0, 0.0, 0.0))]
    assert reds


def test_contours_nearest_value_noted(tiny, caplog):
    with caplog.at_level(logging.WARNING, logger="trajdb.plots"):
        fig = c2.fig_contours(tiny, "hop_length", vary="ustar", d=5e-4)
    assert "nearest to 0.0005" in fig.get_suptitle()
    assert "6.0e-04" in fig.get_suptitle()
    assert any("nearest" in r.message for r in caplog.records)


@pytest.mark.parametrize("vary,n", [("phi1", 3), ("ustar", 2), ("d", 2)])
def test_energy_gain(tiny, vary, n):
    fig = c2.fig_energy_gain(tiny, vary=vary, d=3e-4, ustar=0.6)
    assert_image(fig)
    assert len(data_axes(fig)) == n
    assert "e_0/e_1" in fig.get_suptitle()
    assert labels(fig, "x") == {r"$e_1$ [J]"}


def test_inputs(tiny):
    fig = c2.fig_inputs(tiny)
    assert_image(fig)
    (ax,) = data_axes(fig)
    assert (ax.get_xlabel(), ax.get_ylabel(), ax.get_zlabel()) == (
        r"$e_1$ [J]", r"$\theta_1$ [deg]", r"$\varphi_1$ [deg]")
    assert len(ax.collections[0].get_offsets()) == 27


def test_outputs(tiny):
    fig = c2.fig_outputs(tiny, ustar=0.6)
    assert_image(fig)
    axes = data_axes(fig)
    assert len(axes) == 2
    assert {(ax.get_xlabel(), ax.get_ylabel(), ax.get_zlabel()) for ax in axes} == {
        (r"$e_0$ [J]", r"$\theta_0$ [deg]", r"$\varphi_0$ [deg]")}


@pytest.mark.parametrize("vary", ["ustar", "d"])
def test_vector_field(tiny, vary):
    fig = c2.fig_vector_field(tiny, vary=vary, d=3e-4, ustar=0.6)
    assert_image(fig)
    axes = data_axes(fig)
    assert len(axes) == 2
    assert labels(fig, "x") == {r"$e$ [J]"}
    assert labels(fig, "y") == {r"$\theta$ [deg]"}
    # one arrow per landed (e1, theta1) node
    quivers = [col for col in axes[0].collections if col.__class__.__name__ == "Quiver"]
    assert len(quivers) == 1 and quivers[0].N == 9


def test_too_small_database_raises(tiny):
    with pytest.raises(c2.InsufficientData):
        c2.fig_contours(tiny.isel(theta1=[0]), "hop_length")


def test_make_chapter2(tiny_path, tmp_path):
    out = tmp_path / "figs"
    paths = c2.make_chapter2(tiny_path, out, dpi=40)
    stems = {p.stem for p in paths}
    assert len(stems) == 29 and len(paths) == 29
    for n in ("04", "05", "06", "07", "08a", "09b", "10a", "11b", "12a", "13b", "14a", "15b",
              "16a", "18", "19", "20", "21a", "22b"):
        assert any(s.startswith(f"fig2_{n}_") for s in stems), n
    for p in paths:
        assert p.is_file() and p.stat().st_size > 1000
    png = next(p for p in paths if p.suffix == ".png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    info = Image.open(png).info  # provenance in the PNG text chunks
    assert info["Title"] == f"{png.stem}, reference thesis Chapter 2"
    assert info["Software"].startswith("trajdb ")
    prov = json.loads(info["Comment"])
    assert "tiny.nc" in prov["database"] and prov["figure_module"] == "trajdb.plots.chapter2"
    assert not list(out.glob(".*tmp*"))  # atomic writes leave nothing behind


def test_chapter2_reexports_the_figure_functions():
    from trajdb.plots import fields, maps, style, trajectories

    assert c2.fig_timestep_rule is trajectories.fig_timestep_rule
    assert c2.fig_trajectories is trajectories.fig_trajectories
    assert c2.fig_contours is maps.fig_contours and c2.fig_energy_gain is maps.fig_energy_gain
    assert c2.fig_inputs is maps.fig_inputs and c2.fig_outputs is maps.fig_outputs
    assert c2.fig_vector_field is fields.fig_vector_field
    assert c2.InsufficientData is style.InsufficientData
    assert all(hasattr(c2, name) for name in c2.__all__)


def test_make_chapter2_skips_what_a_small_database_cannot_draw(tmp_path, caplog):
    path = tmp_path / "thin.nc"
    build_database(THIN, path, method="adaptive", scheduler="synchronous", progress=False)
    with caplog.at_level(logging.WARNING, logger="trajdb.plots"):
        paths = c2.make_chapter2(path, tmp_path / "figs", formats=("pdf",), dpi=30)
    stems = {p.stem for p in paths}
    assert "fig2_04_timestep_rule" in stems and "fig2_18_inputs" in stems
    assert not any(s.startswith("fig2_08") for s in stems)
    assert any("skipping fig2_08a" in r.message for r in caplog.records)
    pdfs = [p for p in paths if p.suffix == ".pdf"]
    assert len(pdfs) == len(stems) and all(p.read_bytes()[:5] == b"%PDF-" for p in pdfs)


def test_make_chapter2_rejects_unknown_format(tiny_path, tmp_path):
    with pytest.raises(ValueError, match="formats"):
        c2.make_chapter2(tiny_path, tmp_path, formats=("gif",))


def test_nearest_value_and_levels(tiny, caplog):
    from trajdb.plots.style import auto_levels, default_levels, nearest_value, nearest_values

    assert nearest_value(tiny, "d", 3e-4) == (3e-4, "")
    with caplog.at_level(logging.WARNING, logger="trajdb.plots"):
        assert nearest_value(tiny, "d", 5e-4) == (6e-4, "nearest to 0.0005")  # nearest in log d
    assert "nearest value" in caplog.text
    assert nearest_values(tiny, "ustar", [0.3, 0.31, 0.6]) == [(0.3, ""), (0.6, "")]  # 0.31 -> 0.3 dropped
    np.testing.assert_allclose(auto_levels([0.013, 0.4, np.nan, -1.0]), [0.01, 0.02, 0.05, 0.1, 0.2, 0.5])
    np.testing.assert_allclose(default_levels("energy_gain", [0.05, 2.0]),
                               [0.1, 0.125, 0.16, 0.2, 0.25, 0.32, 0.4, 0.5, 0.63, 0.8, 1.0, 1.25, 1.6, 2.0])
    with pytest.raises(c2.InsufficientData):
        auto_levels([np.nan, 0.0])
