"""Issue 15, item 2: the (alpha_sup, e_min) regime map of Algorithm 3, cell by cell equal to single runs."""

from __future__ import annotations

import xarray as xr

from trajdb.studies.maps import des_regime_map, regime_sweep

QUICK = {"des.t_final": 0.4, "des.t_transient": 0.2}


def test_each_cell_is_the_des_run_of_its_parameters(sim_database):
    from trajdb.simulate.des import run_des

    alpha, emin = (0.4, 0.9), (1e-9, 5e-8)
    m = des_regime_map(alpha_sup=alpha, e_min=emin, overrides=QUICK, database=sim_database, progress=False)
    assert m["regime"].dims == ("alpha_sup", "e_min") and m["regime"].shape == (2, 2)
    for i, a in enumerate(alpha):
        for j, e in enumerate(emin):
            one = run_des("table53", database=sim_database, record_events=False,
                          overrides={**QUICK, "impact.dissipation.alpha_inf": round(a - 0.4, 6),
                                     "impact.dissipation.alpha_sup": a, "impact.ejection.e_min": e})
            assert float(m["mean_N"][i, j]) == one.attrs["mean_N"]
            assert float(m["balance"][i, j]) == one.attrs["balance"]
            assert float(m["f_out"][i, j]) == one.attrs["f_out"]
            assert int(m["regime"][i, j]) == (0 if one.attrs["steady_state"] == 1 else
                                              1 if one.attrs["imbalance"] > 0.05 or one.attrs["stop_reason"] != "t_final"
                                              else 2)
    assert m.attrs["tasks_run"] == 4 and m.attrs["tasks_per_second"] > 0


def test_regime_sweep_covers_the_grid_alpha_slowest():
    sw = regime_sweep(alpha_sup=(0.4, 0.6, 0.8), e_min=(1e-9, 1e-8))
    labels = [c for c, _, _ in sw.cases]
    assert len(labels) == 6 and labels[0] == "alpha in [0, 0.4], e_min = 1e-09 J" and \
        labels[-1] == "alpha in [0.4, 0.8], e_min = 1e-08 J"
    setups = [s for _, _, s in sw.cases]
    d = setups[3].impact.dissipation
    assert (d.alpha_inf, d.alpha_sup, setups[3].impact.ejection.e_min) == (0.2, 0.6, 1e-8)


def test_make_map_writes_figure_table_and_file(sim_database, tmp_path, monkeypatch):
    import trajdb.studies.maps as maps
    from trajdb.reports.maps import make_map

    monkeypatch.setattr(maps, "DEFAULT_ALPHA_SUP", (0.4, 0.6, 0.8, 0.9, 0.95))
    monkeypatch.setattr(maps, "DEFAULT_E_MIN", (1e-9, 5e-9, 2e-8, 5e-8, 1e-7))
    files = make_map(tmp_path / "m", database=sim_database, workers=1, quick=True, progress=False)
    assert sorted(f.name for f in files) == ["des_regime_map.csv", "des_regime_map.md", "des_regime_map.nc",
                                             "fig_des_regime_map.png"]
    md = (tmp_path / "m" / "des_regime_map.md").read_text()
    assert "tasks/s" in md and "| alpha_sup |" in md
    with xr.open_dataset(tmp_path / "m" / "des_regime_map.nc") as ds:
        assert ds["regime"].attrs["flag_meanings"].split() == ["steady", "runaway", "not_steady_decaying_or_fluctuating"]
        assert ds.sizes["alpha_sup"] >= 2 and ds["imbalance"].attrs["units"] == "1"


def test_flux_map_figure_draws_one_grain_size_or_one_ustar():
    """The figure takes any grid of the study, a single row or column included (Datasets in, Figure out)."""
    import numpy as np

    from trajdb.plots.study_maps import fig_des_flux_map

    def dataset(ustar, d):
        rng = np.random.default_rng(3)
        nd, nu, na = len(d), len(ustar), 2
        q = rng.uniform(0.01, 0.2, (nd, nu))
        qa = rng.uniform(0.01, 0.2, (nd, na))
        return xr.Dataset({"Q": (("d", "ustar"), q), "steady": (("d", "ustar"), np.ones((nd, nu), int)),
                           "ustar_ft": ("d", np.full(nd, 0.25)), "Q_alg1": (("d", "alg1"), qa),
                           "Q_ratio": (("d", "alg1"), rng.uniform(0.9, 1.1, (nd, na))),
                           "ustar_alg1": ("alg1", [0.4, 0.5]), "role_alg1": ("alg1", [0, 1])},
                          coords={"d": d, "ustar": ustar})

    for ustar, d in (([0.3, 0.5, 0.7], [2.5e-4]), ([0.5], [2e-4, 4e-4]), ([0.5], [3e-4]),
                     ([0.3, 0.5], [2e-4, 4e-4])):
        fig = fig_des_flux_map(dataset(ustar, d))
        assert len(fig.axes) >= 3
        assert fig.axes[0].get_title().startswith("(a)")
