"""``make_flux_map`` on a map of four cells: the figure, table and file it writes (the quick map of
``trajdb figures`` itself, 6 cells, is in test_flux_map.py and runs with ``make test-all``)."""

import xarray as xr

from trajdb.studies import flux_map as fm

#: four cells: two diameters (the figure needs two per axis), a reference and a held-out u*
FOUR_CELLS = dict(diameters=(2.0e-4, 4.0e-4), ustars=(0.45, 0.6), reference_ustar=(0.6,), check_ustar=(0.45,),
                 axes=fm.QUICK_AXES, state_step=0.3, des_times=(1.2, 0.6),
                 overrides={"time.t_final": 1.2, "sampling.t_start": 0.6, "sampling.n_samples": 12})


def test_make_flux_map_writes_figure_table_and_file_of_four_cells(tmp_path, monkeypatch):
    from trajdb.plots.study_maps import make_flux_map

    from .test_cf_outputs import cf_problems

    real = fm.flux_map

    def small(config, *, scheduler=None, family_root, progress, seed):
        return real(config, scheduler=scheduler, family_root=family_root, progress=progress, seed=seed,
                    **FOUR_CELLS)

    monkeypatch.setattr(fm, "flux_map", small)
    files = make_flux_map(tmp_path / "m", workers=1, progress=False)
    assert sorted(f.name for f in files) == ["des_flux_map.csv", "des_flux_map.md", "des_flux_map.nc",
                                             "fig_des_flux_map.png"]
    md = (tmp_path / "m" / "des_flux_map.md").read_text()
    assert "tasks/s" in md and "held out" in md and "| d |" in md
    assert cf_problems(tmp_path / "m" / "des_flux_map.nc") == []
    with xr.open_dataset(tmp_path / "m" / "des_flux_map.nc") as ds:
        assert ds["Q"].attrs["units"] == "kg m-1 s-1" and ds.sizes["d"] == 2 and ds.sizes["ustar"] == 2
        assert ds["role_alg1"].attrs["flag_meanings"] == "family_shape held_out_check"
    assert (tmp_path / "m" / "families").is_dir()
    assert (tmp_path / "m" / "fig_des_flux_map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
