"""The DES with wind feedback and turbulence against Algorithm 1 with both (issue: the fast path keeps up).

For each u* of an Algorithm 1 preset with ``flow.feedback = "kok2009"`` and ``[turbulence] model =
"langevin"`` (e.g. pipelines/calibrated/creyssels242.toml):

1. Algorithm 1 runs with feedback and turbulence over ``seeds`` seeds (:func:`trajdb.studies.flux.ustar_sweep`,
   seed k), their mean steady tau_p(z) gives the family's stress shape
   (:func:`trajdb.studies.lookup_feedback.family_from_saltation`, as the deterministic validation path does);
2. the stochastic wind family of that shape (:func:`trajdb.stochastic_family.stochastic_family_lookup`, the
   preset's own turbulence settings, states every :func:`~trajdb.studies.family_shape.state_step_for`) is
   built (timed, written once, reused from ``family_root``);
3. the DES with feedback (:mod:`trajdb.simulate.des_feedback`, its Python slab loop: the compiled one takes
   deterministic families only) runs on it with the same turbulence (:func:`turbulent_des_setup`), run k from
   ``SeedSequence(seed).spawn(seeds)[k]``;

and :func:`compare_turbulent` tabulates Q and mean N of both paths (mean +- standard error over seeds), their
ratios with the standard error of the ratio, and the wall times (the family build included).
``python -m trajdb.studies.stochastic_feedback OUT.json u* ...`` runs it.
"""

from __future__ import annotations

import json
import math
import time
import tomllib
from dataclasses import asdict
from pathlib import Path

import numpy as np

__all__ = ["turbulent_des_setup", "stochastic_settings_for", "turbulent_family", "compare_turbulent",
           "iteration_family", "open_preset_family", "ITERATION_REALISATIONS",
           "FAMILY_AXES_TURBULENT", "CENTER_AXES_TURBULENT"]

#: (e1 [J], theta1, phi1 [degree]) axes of a stochastic family.  e1 from 1e-11 J (3 cm/s at 242 um: below it a
#: grain settles, the DES's energy floor) to 3e-6 J (17 m/s); theta1 from 10 degree (the DES flies a steeper launch
#: at 10, as it does at any grid's edge: the channel x_impact / L_vac grows as 1 / sin theta1 towards the vertical,
#: and a node at 0.25 degree made the interpolated hops of a cell [0.25, 30] degree ~8x too long -- measured: the
#: DES's Q 8.5x Algorithm 1's with it, 1.38x without it on a coarse test family) to 85 degree (a flatter launch is
#: flown at 85: with the Newmark rule of :data:`trajdb.stochastic_family.FAMILY_SETTINGS` a slow grazing hop has
#: fewer than the 10 steps a flight needs); phi1 every 45 degree (the center carries the finer variation).
FAMILY_AXES_TURBULENT = {"e1": tuple(float(e) for e in np.geomspace(1e-11, 3e-6, 12)),
                         "theta1": (10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 77.5, 85.0),
                         "phi1": (0.0, 45.0, 90.0, 180.0)}
#: The center's (deterministic, mean-wind) axes: twice as dense in e1, 5-degree theta1, 30-degree phi1.
CENTER_AXES_TURBULENT = {"e1": tuple(float(e) for e in np.geomspace(1e-11, 3e-6, 23)),
                         "theta1": tuple(float(t) for t in np.arange(10.0, 85.1, 5.0)),
                         "phi1": tuple(float(p) for p in np.arange(0.0, 180.1, 30.0))}


def stochastic_settings_for(cfg, realisations: int):
    """The stochastic family's settings (:data:`trajdb.stochastic_family.FAMILY_SETTINGS`, ``realisations``) with
    the turbulence of the Algorithm 1 setup ``cfg``."""
    from trajdb.stochastic_db import StochasticSettings
    from trajdb.stochastic_family import FAMILY_SETTINGS

    return StochasticSettings.from_mapping({**FAMILY_SETTINGS, "realisations": int(realisations)},
                                           asdict(cfg.turbulence))


def turbulent_des_setup(config, *, ustar: float, family_folder, overrides=None, t_final=None, t_transient=None):
    """:func:`trajdb.studies.lookup_feedback.des_setup_from_saltation` with the preset's ``[turbulence]`` and
    ``trajectory.outside = "nan"`` (a stochastic family integrates nothing)."""
    from trajdb.setup import load_saltation_config, load_setup
    from trajdb.studies.lookup_feedback import des_setup_from_saltation

    cfg = load_saltation_config(config, overrides)
    plain = dict(overrides or {})
    plain["turbulence.model"] = "none"
    base = des_setup_from_saltation(config, ustar=ustar, family_folder=family_folder, overrides=plain,
                                    t_final=t_final, t_transient=t_transient)
    doc = tomllib.loads(base.toml)
    doc["turbulence"] = asdict(cfg.turbulence)
    doc["trajectory"]["outside"] = "nan"
    return load_setup(doc, algorithm="des")


def turbulent_family(cfg, ustar: float, level, tau_p, root, *, realisations: int, workers: int = 1,
                     axes=None, center_axes=None):
    """(lookup, reused, build seconds) of the stochastic family of Algorithm 1's tau_p(z) at its ``level``."""
    from trajdb.stochastic_family import stochastic_family_folder, stochastic_family_lookup
    from trajdb.studies.family_shape import state_step_for
    from trajdb.studies.lookup_feedback import family_from_saltation, family_states

    axes = axes or FAMILY_AXES_TURBULENT
    center_axes = center_axes or CENTER_AXES_TURBULENT
    lo, hi = cfg.bed.bounds()
    fam = family_from_saltation(level, tau_p, d=0.5 * (lo + hi), ustar=float(ustar), z0=cfg.flow.z0,
                                physics=cfg.physics, states=family_states(float(ustar), state_step_for(ustar)),
                                source=f"Algorithm 1 {cfg.name} (turbulence on) at u* = {float(ustar):g} m/s")
    settings = stochastic_settings_for(cfg, realisations)
    folder = stochastic_family_folder(root, fam, settings, axes, center_axes)
    t = time.perf_counter()
    lookup, reused = stochastic_family_lookup(fam, folder, settings, **axes, center_axes=center_axes,
                                              workers=workers)
    return lookup, reused, time.perf_counter() - t


#: Realisations per node of the families the shape iteration builds with turbulence on.
ITERATION_REALISATIONS = 100  # trajdb.stochastic_family.FAMILY_SETTINGS's (its measurement is there)


def iteration_family(config, family, root, overrides, des_times, realisations: int | None = None):
    """(lookup, reused, folder, DES setup) of one iteration of :mod:`trajdb.studies.family_shape` with turbulence
    on: the stochastic family of ``family`` (built or reused under ``root``) and the turbulent DES setup of
    ``des_times`` = (t_final, t_transient) [s]."""
    from trajdb.setup import load_saltation_config
    from trajdb.stochastic_family import stochastic_family_folder, stochastic_family_lookup

    cfg = load_saltation_config(config, overrides)
    settings = stochastic_settings_for(cfg, ITERATION_REALISATIONS if realisations is None else realisations)
    folder = stochastic_family_folder(root, family, settings, FAMILY_AXES_TURBULENT, CENTER_AXES_TURBULENT)
    lookup, reused = stochastic_family_lookup(family, folder, settings, **FAMILY_AXES_TURBULENT,
                                              center_axes=CENTER_AXES_TURBULENT)
    setup = turbulent_des_setup(config, ustar=family.ustar, family_folder=folder, overrides=overrides,
                                t_final=des_times[0], t_transient=des_times[1])
    return lookup, reused, folder, setup


def open_preset_family(config, folder, *, ustar: float, overrides=None):
    """(lookup, DES setup) of a kept family folder for a preset at u*: a stochastic family with the turbulent
    DES setup, or a wind family with the plain one."""
    from trajdb.family import FamilyLookup
    from trajdb.stochastic_family import StochasticFamilyLookup, is_stochastic_family
    from trajdb.studies.lookup_feedback import des_setup_from_saltation

    if is_stochastic_family(folder):
        return StochasticFamilyLookup(folder), turbulent_des_setup(config, ustar=ustar, family_folder=folder,
                                                                   overrides=overrides)
    return FamilyLookup(folder), des_setup_from_saltation(config, ustar=ustar, family_folder=folder,
                                                          overrides=overrides)


def _mean_se(v):
    v = np.asarray(v, float)
    return float(v.mean()), (float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else float("nan"))


def _ratio(a, sa, b, sb):
    r = a / b
    return r, abs(r) * math.sqrt((sa / a) ** 2 + (sb / b) ** 2) if a and b else float("nan")


def compare_turbulent(config, ustars, family_root, *, seeds: int = 3, seed: int = 0, realisations: int = 100,
                      overrides=None, workers: int = 1, progress=print) -> list[dict]:
    """One row per u* (module docstring): Q and mean N of both paths over ``seeds`` seeds, ratios +- SE, walls."""
    from trajdb.setup import load_saltation_config
    from trajdb.simulate.des_feedback import simulate_des_feedback
    from trajdb.studies.flux import ustar_sweep

    cfg = load_saltation_config(config, overrides)
    if not (cfg.turbulence.active and cfg.flow.feedback == "kok2009"):
        raise ValueError(f"{cfg.name}: needs flow.feedback = 'kok2009' and turbulence.model = 'langevin'")
    rows = []
    seqs = np.random.SeedSequence(seed).spawn(seeds)
    for u in ustars:
        u = float(u)
        sweeps = [ustar_sweep(config, [u], seed=seed + k, overrides=overrides, progress=False) for k in range(seeds)]
        tau = np.mean([s.tau_p.values[0] for s in sweeps], axis=0)
        lookup, reused, t_family = turbulent_family(cfg, u, sweeps[0].level.values, tau, family_root,
                                                    realisations=realisations, workers=workers)
        setup = turbulent_des_setup(config, ustar=u, family_folder=lookup.path, overrides=overrides)
        runs = [simulate_des_feedback(setup, lookup, np.random.default_rng(s)) for s in seqs]
        row = {"ustar": u, "seeds": seeds, "realisations": realisations, "family_reused": int(reused),
               "wall_family_s": t_family, "wall_des_s": [float(r.attrs["wall_time_s"]) for r in runs],
               "wall_alg1_s": [float(s.wall_time.values[0]) for s in sweeps],
               "Q_des": [float(r.attrs["Q"]) for r in runs], "N_des": [float(r.attrs["mean_N"]) for r in runs],
               "Q_alg1": [float(s.Q.values[0]) for s in sweeps], "N_alg1": [float(s.n_airborne.values[0]) for s in sweeps],
               "ustar_surface_des": [float(r.attrs["ustar_surface"]) for r in runs],
               "ustar_surface_alg1": [float(s.ustar_surface.values[0]) for s in sweeps],
               "steady_des": [int(r.attrs["steady_state"]) for r in runs],
               "steady_alg1": [int(s.steady_state.values[0]) for s in sweeps], "engine": runs[0].attrs["des_feedback_engine"]}
        for k in ("Q", "N"):
            a, sa = _mean_se(row[f"{k}_des"])
            b, sb = _mean_se(row[f"{k}_alg1"])
            row[f"{k}_ratio"], row[f"{k}_ratio_se"] = _ratio(a, sa, b, sb)
        rows.append(row)
        if progress:
            progress(f"u* = {u:g}: Q ratio {row['Q_ratio']:.3f} +- {row['Q_ratio_se']:.3f}, N ratio "
                     f"{row['N_ratio']:.3f} +- {row['N_ratio_se']:.3f}; family {t_family:.1f} s, DES "
                     f"{np.median(row['wall_des_s']):.1f} s, Algorithm 1 {np.median(row['wall_alg1_s']):.1f} s (medians)")
    return rows


if __name__ == "__main__":  # pragma: no cover - the validation run: OUT_PREFIX SEEDS M BOX_SIDE_FACTOR u* ...
    import sys

    prefix, n_seeds, m, side = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
    box = {"box.lx": 0.05 * side, "box.ly": 0.05 * side}  # both paths on the same bed (Q is per width)
    for u in (float(x) for x in sys.argv[5:]):
        res = compare_turbulent("pipelines/calibrated/creyssels242.toml", [u], prefix + "_families", seeds=n_seeds,
                                realisations=m, overrides=box, progress=lambda s: print(s, flush=True))
        Path(f"{prefix}_u{u:.5f}.json").write_text(json.dumps(res[0], indent=1))
