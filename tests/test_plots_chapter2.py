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
from trajdb.reports import chapter2 as r2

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
    paths = r2.trajectory_gallery(5e-4, (0.3, 0.6), e1=(1e-8, 1e-7), theta1=(30.0, 60.0),
                                  phi1=(0.0, 90.0), method="adaptive")
    fig = c2.fig_trajectories(paths, scale=scale)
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


@pytest.mark.slow  # all 29 figures; quick: test_make_chapter2_skips_..., the per-figure tests, test_plots_writer
def test_make_chapter2(tiny_path, tmp_path):
    out = tmp_path / "figs"
    paths = r2.make_chapter2(tiny_path, out, dpi=40)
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
    with caplog.at_level(logging.WARNING, logger="trajdb.reports"):
        paths = r2.make_chapter2(path, tmp_path / "figs", formats=("pdf",), dpi=30)
    stems = {p.stem for p in paths}
    assert "fig2_04_timestep_rule" in stems and "fig2_18_inputs" in stems
    assert not any(s.startswith("fig2_08") for s in stems)
    assert any("skipping fig2_08a" in r.message for r in caplog.records)
    pdfs = [p for p in paths if p.suffix == ".pdf"]
    assert len(pdfs) == len(stems) and all(p.read_bytes()[:5] == b"%PDF-" for p in pdfs)


def test_make_chapter2_rejects_unknown_format(tiny_path, tmp_path):
    with pytest.raises(ValueError, match="formats"):
        r2.make_chapter2(tiny_path, tmp_path, formats=("gif",))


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


# --------------------------------------------------------------------------
# Issue 14, item 7: ticks, labels and layout checked with the renderer; no empty folder on bad input
# --------------------------------------------------------------------------

def drawn(fig: Figure):
    """``fig`` drawn on an Agg canvas; returns its renderer."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig).draw()
    return fig.canvas.get_renderer()


def tick_labels(axis):
    """The major tick labels an axis shows: within its view and not empty."""
    lo, hi = sorted(axis.get_view_interval())
    span = hi - lo
    return [t.label1 for t in axis.get_major_ticks()
            if lo - 1e-9 * span <= t.get_loc() <= hi + 1e-9 * span and t.label1.get_visible() and t.label1.get_text()]


def overlapping(texts, renderer):
    ext = [(t.get_text(), t.get_window_extent(renderer)) for t in texts]
    return [(a, b) for i, (a, ea) in enumerate(ext) for b, eb in ext[i + 1:] if ea.overlaps(eb)]


def test_symlog_axes_label_every_decade():
    """Fig. 2.6: 0 and every decade from 10 linthresh up, on both signs, labelled, no two labels touching
    (0.1 was missing: every other decade was labelled)."""
    linthresh = 1e-3
    fig = c2.fig_trajectories(r2.trajectory_gallery(5e-4, (0.3,), e1=(1e-9, 5e-7), theta1=(10.0, 80.0),
                                                    phi1=(0.0, 175.0), method="adaptive"), linthresh=linthresh)
    renderer = drawn(fig)
    ax_xy = data_axes(fig)[1]  # the lower panel carries the x labels
    for axis, smallest in ((ax_xy.xaxis, 10 * linthresh), (ax_xy.yaxis, linthresh)):
        lo, hi = sorted(axis.get_view_interval())
        shown = {float(t.get_text().replace("\N{MINUS SIGN}", "-")) for t in tick_labels(axis)}
        want = {0.0} | {s * 10.0 ** k for k in range(-3, 3) for s in (1, -1)
                        if 10.0 ** k >= smallest * (1 - 1e-9) and lo <= s * 10.0 ** k <= hi}
        assert want <= shown, (axis.axis_name, sorted(want - shown))
        assert overlapping(tick_labels(axis), renderer) == []
    assert {0.1, -0.1, 1.0} <= {float(t.get_text().replace("\N{MINUS SIGN}", "-")) for t in tick_labels(ax_xy.xaxis)}


def test_symlog_decades_locator():
    from trajdb.plots.trajectories import SymlogDecades

    np.testing.assert_array_equal(SymlogDecades(0.01).tick_values(-0.3, 1.5), [-0.1, -0.01, 0.0, 0.01, 0.1, 1.0])
    np.testing.assert_array_equal(SymlogDecades(1e-3).tick_values(0.0, 0.2), [0.0, 0.001, 0.01, 0.1])


def test_timestep_rule_contour_labels_inside_the_axes():
    """Fig. 2.4: every contour level labelled once, each label wholly inside the map (they were cut by the
    frame)."""
    fig = c2.fig_timestep_rule()
    renderer = drawn(fig)
    ax_map = data_axes(fig)[0]
    box = ax_map.get_window_extent(renderer)
    (cs,) = [c for c in ax_map.collections if hasattr(c, "levels")]
    texts = [t for t in ax_map.texts if t.get_text()]
    for t in texts:
        e = t.get_window_extent(renderer)
        assert box.x0 <= e.x0 and e.x1 <= box.x1 and box.y0 <= e.y0 and e.y1 <= box.y1, t.get_text()
    assert sorted(float(t.get_text()) for t in texts) == pytest.approx(list(cs.levels)) and len(texts) >= 3


def _projected_box(ax):
    """Display-coordinate bounding box of the 3-D axes' data cube as drawn."""
    import itertools

    from matplotlib.transforms import Bbox
    from mpl_toolkits.mplot3d import proj3d

    corners = np.array(list(itertools.product(ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d())))
    x, y, _ = proj3d.proj_transform(*corners.T, ax.M)
    d = ax.transData.transform(np.column_stack([x, y]))
    return Bbox.from_extents(d[:, 0].min(), d[:, 1].min(), d[:, 0].max(), d[:, 1].max())


def _nine_diameters(ds):
    """``ds`` with its d axis stretched to nine values (copies of its panels): the layout of Fig. 2.19."""
    import xarray as xr

    d = np.linspace(2e-4, 1e-3, 9)
    return xr.concat([ds.isel(d=[k % ds.sizes["d"]]).assign_coords(d=[v]) for k, v in enumerate(d)], dim="d")


@pytest.mark.parametrize("nine", [False, True])
def test_outputs_3d_panels_big_and_uncluttered(tiny, nine):
    """Fig. 2.19: no two tick labels of an axis overlap, no panel's labels run into another panel or off the
    page, and the drawn boxes fill a good part of the figure (they were small)."""
    ds = _nine_diameters(tiny) if nine else tiny
    fig = c2.fig_outputs(ds, ustar=0.6)
    renderer = drawn(fig)
    axes = [ax for ax in fig.axes if ax.name == "3d"]
    assert len(axes) == (9 if nine else 2)
    texts = []
    for ax in axes:
        own = [ax.title]
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            labels = tick_labels(axis)
            assert 2 <= len(labels) <= 4, (axis.axis_name, [t.get_text() for t in labels])
            assert overlapping(labels, renderer) == [], axis.axis_name
            own += [*labels, axis.label]
        texts.append([t.get_window_extent(renderer) for t in own if t.get_text()])
    page = fig.bbox
    for i, own in enumerate(texts):
        for e in own:
            assert page.x0 <= e.x0 and e.x1 <= page.x1 and page.y0 <= e.y0 and e.y1 <= page.y1
            for j, ax in enumerate(axes):
                if j != i:
                    assert not e.overlaps(_projected_box(ax)), (i, j)
                    assert not any(e.overlaps(o) for o in texts[j]), (i, j)
    filled = sum(b.width * b.height for b in map(_projected_box, axes)) / (page.width * page.height)
    assert filled >= (0.4 if nine else 0.3), filled


def test_bad_database_leaves_no_output_folder(tmp_path):
    """`trajdb figures chapter2` with a missing or broken database: one line, exit 2, no folder made."""
    from trajdb.cli import main

    junk = tmp_path / "junk.nc"
    junk.write_text("not a NetCDF file")
    for bad in (tmp_path / "missing.nc", junk):
        out = tmp_path / f"out_{bad.stem}"
        assert main(["figures", "chapter2", "--database", str(bad), "--out", str(out)]) == 2
        assert not out.exists()


@pytest.mark.parametrize("case", ["chapter5_sim missing", "chapter5_sim junk", "validation measurements missing",
                                  "validation measurements junk", "validation config missing",
                                  "impact measurements missing", "impact measurements junk", "feedback preset missing"])
def test_other_figure_makers_check_their_inputs_before_making_the_folder(tmp_path, case):
    from trajdb.reports.chapter5 import make_chapter5_sim
    from trajdb.reports.feedback import make_feedback
    from trajdb.reports.impact import make_impact
    from trajdb.reports.validation import make_validation

    (tmp_path / "junk.nc").write_text("not a NetCDF file")
    (tmp_path / "junk.json").write_text("{not json")
    missing = tmp_path / "missing"
    make = {
        "chapter5_sim missing": lambda o: make_chapter5_sim(o, database=missing.with_suffix(".nc")),
        "chapter5_sim junk": lambda o: make_chapter5_sim(o, database=tmp_path / "junk.nc"),
        "validation measurements missing": lambda o: make_validation(o, measurements=missing.with_suffix(".json")),
        "validation measurements junk": lambda o: make_validation(o, measurements=tmp_path / "junk.json"),
        "validation config missing": lambda o: make_validation(o, config=missing.with_suffix(".toml")),
        "impact measurements missing": lambda o: make_impact(o, measurements=missing.with_suffix(".json")),
        "impact measurements junk": lambda o: make_impact(o, measurements=tmp_path / "junk.json"),
        "feedback preset missing": lambda o: make_feedback(o, presets={"x": str(missing.with_suffix(".toml"))}),
    }[case]
    out = tmp_path / "out"
    with pytest.raises((FileNotFoundError, ValueError)):
        make(out)
    assert not out.exists()
