"""Maps over two parameters, one sweep task per cell: what no single run shows.

:func:`des_regime_map` runs Algorithm 3 (the thesis's model, Table 5.3) at
every (alpha_sup, e_min) of a grid (the restitution interval
[alpha_sup - 0.4, alpha_sup] of Dissipation Model 1, as in Fig. 5.22 (b)) — Fig. 5.22 (b) and (c) generalised from
one change at a time to the whole plane — and returns, per cell, whether
the run reached a steady state or ran away, the mean number of grains and
the two sides of the Eq. (5.1) balance N_in f_in = f_out.  The cells are the
cases of a :class:`~trajdb.setup.Sweep` run by :func:`trajdb.studies.sweep.run_sweep`,
so the map runs on any scheduler (a 2-worker LocalCluster by default in
``trajdb figures map``) with the same results.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
import xarray as xr

__all__ = ["regime_sweep", "des_regime_map", "DEFAULT_ALPHA_SUP", "DEFAULT_E_MIN"]

#: Upper end of the restitution interval [alpha_sup - 0.4, alpha_sup] of Dissipation Model 1: the intervals of
#: Fig. 5.22 (b) and Table 5.3 ([0.0, 0.4], [0.2, 0.6], [0.4, 0.8], [0.5, 0.9]) all have the width 0.4.
DEFAULT_ALPHA_SUP = tuple(float(x) for x in np.round(np.linspace(0.4, 0.99, 20), 3))
#: Width alpha_sup - alpha_inf of the restitution interval of the map.
ALPHA_WIDTH = 0.4
#: Smallest ejection energy e_min [J] of Ejection Model 2, log-spaced around Table 5.3's 5e-9 J.
DEFAULT_E_MIN = tuple(float(f"{x:.3g}") for x in np.geomspace(1e-9, 1e-7, 20))


def regime_sweep(base="table53", alpha_sup=DEFAULT_ALPHA_SUP, e_min=DEFAULT_E_MIN,
                 overrides: Mapping[str, Any] | None = None, width: float = ALPHA_WIDTH):
    """A :class:`~trajdb.setup.Sweep` with one case per (alpha_sup, e_min), alpha_sup varying slowest;
    alpha_inf = max(alpha_sup - width, 0)."""
    from trajdb.setup import Sweep, SweepCase, SweepPanel, load_setup

    over = dict(overrides or {})
    setup = load_setup(base, over or None, algorithm="des")
    cases = tuple(SweepCase(f"alpha in [{max(a - width, 0.0):.3g}, {a:g}], e_min = {e:.3g} J",
                            {"impact.dissipation.alpha_inf": round(max(float(a) - width, 0.0), 6),
                             "impact.dissipation.alpha_sup": float(a), "impact.ejection.e_min": float(e)})
                  for a in alpha_sup for e in e_min)
    sweep = Sweep(name="des_regime_map", figure="5.22 (b, c) generalised",
                  description="Algorithm 3 over (alpha_sup, e_min): steady state or runaway",
                  base=setup, panels=(SweepPanel("", "alpha_sup x e_min", cases),), source=str(setup.source),
                  overrides=over)
    list(sweep.setups())  # every cell validated before anything runs
    return sweep


def des_regime_map(base="table53", alpha_sup=DEFAULT_ALPHA_SUP, e_min=DEFAULT_E_MIN, *, seeds: int = 1,
                   overrides: Mapping[str, Any] | None = None, width: float = ALPHA_WIDTH,
                   **sweep_kwargs) -> xr.Dataset:
    """Run :func:`regime_sweep` and lay its summaries out on (alpha_sup, e_min).

    ``sweep_kwargs`` go to :func:`trajdb.studies.sweep.run_sweep` (scheduler,
    workers, database, out, progress, ...).  Returns a Dataset with
    ``steady`` (fraction of seeds steady), ``runaway`` (1 where a run hit the
    particle or event cap), ``mean_N``, ``balance`` (N_in f_in [Hz]),
    ``f_out`` [Hz] and ``imbalance`` ((N_in f_in - f_out) / f_out) over
    (alpha_sup, e_min), and the sweep's wall time and tasks/s as attributes.
    """
    from trajdb.studies.sweep import run_sweep

    alpha_sup, e_min = tuple(alpha_sup), tuple(e_min)
    sweep = regime_sweep(base, alpha_sup, e_min, overrides, width)
    res = run_sweep(sweep, seeds=seeds, **sweep_kwargs)
    g = res.dataset
    shape = (len(alpha_sup), len(e_min))

    def grid(name):
        return g[name].values.reshape(shape)

    reasons = np.array([_reasons(ds) for _, ds in res.cases]).reshape(shape)
    data = {
        "steady": (("alpha_sup", "e_min"), grid("steady_state_mean"),
                   {"units": "1", "long_name": "fraction of runs that reached a steady state"}),
        "runaway": (("alpha_sup", "e_min"), np.isin(reasons, ["particle_cap", "event_cap"]).astype(np.int8),
                    {"units": "1", "long_name": "1 where a run stopped at the particle or event cap",
                     "flag_values": np.array([0, 1], np.int8), "flag_meanings": "no_cap_reached runaway"}),
        "mean_N": (("alpha_sup", "e_min"), grid("mean_N_mean"),
                   {"units": "1", "long_name": "time-averaged number of airborne grains (mean over seeds)"}),
        "balance": (("alpha_sup", "e_min"), grid("balance_mean"),
                    {"units": "Hz", "long_name": "N_in f_in, the input side of Eq. (5.1) (mean over seeds)"}),
        "f_out": (("alpha_sup", "e_min"), grid("f_out_mean"),
                  {"units": "Hz", "long_name": "f_out, the output side of Eq. (5.1) (mean over seeds)"}),
        "imbalance": (("alpha_sup", "e_min"), grid("imbalance_mean"),
                      {"units": "1", "long_name": "(N_in f_in - f_out) / f_out (mean over seeds)"}),
    }
    coords = {"alpha_sup": ("alpha_sup", np.array(alpha_sup),
                            {"units": "1", "long_name": "upper end of the restitution interval (Eq. 4.2)"}),
              "e_min": ("e_min", np.array(e_min), {"units": "J", "long_name": "minimum ejection energy (§4.2.2)"})}
    tol = float(sweep.base.des.steady_tolerance)
    steady = grid("steady_state_mean") >= 1.0
    grows = np.isin(reasons, ["particle_cap", "event_cap"]) | (grid("imbalance_mean") > tol)
    data["regime"] = (("alpha_sup", "e_min"), np.where(steady, 0, np.where(grows, 1, 2)).astype(np.int8),
                      {"units": "1", "long_name": "regime of the run(s) of the cell",
                       "flag_values": np.array([0, 1, 2], np.int8),
                       "flag_meanings": "steady runaway not_steady_decaying_or_fluctuating",
                       "comment": f"steady: every run reached T_final with |N_in f_in - f_out| <= {tol:g} f_out "
                                  f"(Eq. 5.1); runaway: a run hit the particle or event cap, or N_in f_in > "
                                  f"(1 + {tol:g}) f_out; otherwise not steady"})
    out = xr.Dataset(data, coords=coords)
    tasks = res.n_tasks_run
    out.attrs.update({k: v for k, v in g.attrs.items() if k.startswith(("sweep_", "root_seed", "n_seeds",
                                                                        "base_setup", "database", "lookup"))})
    out.attrs.update({"alpha_width": float(width), "alpha_inf": "max(alpha_sup - alpha_width, 0)",
                      "n_cells": int(np.prod(shape)),
                      "tasks_run": tasks, "wall_seconds": round(res.wall_s, 3),
                      "tasks_per_second": round(tasks / res.wall_s, 3) if res.wall_s > 0 else float("nan")})
    return out


def _reasons(ds) -> str:
    """The worst stop reason of a case's runs: a cap if any run hit one."""
    r = ds["stop_reason"].values if "stop_reason" in ds else np.array([ds.attrs.get("stop_reason", "")])
    r = [str(x) for x in np.atleast_1d(r)]
    for cap in ("particle_cap", "event_cap"):
        if cap in r:
            return cap
    return r[0] if r else ""
