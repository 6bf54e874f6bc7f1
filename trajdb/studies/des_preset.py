"""The discrete-event simulation with wind feedback run from an Algorithm 1 feedback preset (``trajdb des``).

``trajdb des --config pipelines/feedback/quartz242.toml --set flow.ustar=0.6``
runs Algorithm 3 with feedback (:func:`trajdb.simulate.des_feedback.simulate_des_feedback`)
on the wind family of the preset's (d, u*, z0):

* the family's stress shape is iterated to self-consistency on the DES itself
  (:func:`trajdb.studies.family_shape.self_consistent_family`, adaptive damping), from the closed form
  scaled to the preset's grain size (:func:`trajdb.studies.family_shape.start_shape`): no Algorithm 1
  run is needed;
* the families go to a kept cache folder (:func:`default_family_cache`:
  ``$TRAJDB_CACHE_DIR/families``, else ``~/.cache/trajdb/families``), each
  under a digest of what it is built from; the outcome of the iteration (which
  family it ended on, its history) is kept there as ``shapes/<name>_<digest>.json``,
  the digest of the whole setup (as TOML, overrides applied), the root seed and
  the iteration's settings, so a rerun with the same inputs reuses it and only runs the DES;
* run i uses ``SeedSequence(root_seed).spawn(seeds)[i]``; run 0 is the last run of the
  iteration (the same stream on the same family), so the result does not depend on whether
  the family was built now or found in the cache.

A preset with turbulence (``turbulence.model = 'langevin'``) runs on a stochastic wind family
(:mod:`trajdb.stochastic_family`) with the turbulent DES.  Its shape is iterated first on the deterministic DES
(wind families: the coarse and final stages as above), the window's hops flown with the preset's Langevin
fluctuations in the wind of the window's u*_s (:func:`trajdb.studies.family_shape.shape_from_flights`); then one
turbulent step (:data:`trajdb.studies.family_shape.TURBULENT_STEPS`) builds the only stochastic family
(:func:`trajdb.studies.turbulent_family.iteration_family`, M =
:data:`~trajdb.studies.turbulent_family.ITERATION_REALISATIONS`, its states thinned above the deterministic DES's
u*_s: :func:`~trajdb.studies.family_shape.turbulent_states`, its e1 axis cut above a margin over that DES's largest
launch: :func:`~trajdb.studies.turbulent_family.cut_e1_top`) and runs the turbulent DES on it, run 0 of the
result; the iteration is marked converged only if that step gives back its shape (``axes`` / ``coarse_axes``
apply to the wind families; the stochastic one is over
:func:`trajdb.studies.turbulent_family.turbulent_family_axes` of the preset's grain).  Before, every iteration
built a stochastic family (4 at creyssels242, u* = 0.49 m/s).  Measured: :mod:`trajdb.studies.turbulent_end_to_end`.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from trajdb.setup import load_saltation_config

__all__ = ["des_from_preset", "default_family_cache", "check_preset", "SHAPE_RECORD_VERSION"]

logger = logging.getLogger(__name__)

#: Changes when the iteration's algorithm changes, so that records of an older one are not reused (its
#: settings and defaults are in the key already).
SHAPE_RECORD_VERSION = 4


def default_family_cache() -> Path | None:
    """``$TRAJDB_CACHE_DIR/families`` (else ``~/.cache/trajdb/families``); None when the cache is off."""
    from trajdb.lookup_cache import cache_dir

    lookup = cache_dir()
    return None if lookup is None else lookup.parent / "families"


def check_preset(config, overrides: Mapping[str, Any] | None = None):
    """The Algorithm 1 setup of ``config`` (overrides applied), checked to be one the DES with feedback can run:
    ``flow.feedback = 'kok2009'``, no turbulence.  ``ValueError`` naming the field otherwise."""
    cfg = load_saltation_config(config, overrides)
    if cfg.flow.feedback != "kok2009":
        raise ValueError(f"{cfg.name}: flow.feedback = {cfg.flow.feedback!r}; the DES with feedback needs an "
                         "Algorithm 1 preset with flow.feedback = 'kok2009' (e.g. pipelines/feedback/quartz242.toml)")
    if cfg.turbulence.active and cfg.turbulence.model != "langevin":
        raise ValueError(f"{cfg.name}: turbulence.model = {cfg.turbulence.model!r} is not supported by the DES with "
                         "feedback; allowed: 'none' (wind families) or 'langevin' (stochastic wind families)")
    return cfg


def _record_path(root: Path, cfg, root_seed, settings: Mapping[str, Any]) -> Path:
    from trajdb.simulate.common import root_entropy

    doc = {"version": SHAPE_RECORD_VERSION, "setup": cfg.toml, "root_seed": str(root_entropy(root_seed)),
           "settings": settings}
    digest = hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()[:16]
    return root / "shapes" / f"{cfg.name}_{digest}.json"


def _iteration_defaults(cfg=None) -> dict[str, Any]:
    """The iteration's settings that a call does not give: part of the cache key, so that a changed default
    (a tolerance, the axes) is never answered by a record of the old one.  With turbulence on (``cfg``'s), the
    stochastic families' axes of the preset's grain
    (:func:`~trajdb.studies.turbulent_family.turbulent_family_axes`) too."""
    from trajdb.studies import family_shape as fs
    from trajdb.studies import lookup_feedback as lf
    from trajdb.studies import turbulent_family as tf

    turbulent = {}
    if cfg is not None and cfg.turbulence.active:
        from trajdb.studies.turbulent_family import turbulent_family_axes

        lo, hi = cfg.bed.bounds()  # the family's d (trajdb.studies.family_shape)
        turbulent["turbulent_axes"] = turbulent_family_axes(0.5 * (lo + hi), cfg.physics)
    return {**turbulent, "shape_tol": fs.SHAPE_TOL, "noise_factor": fs.NOISE_FACTOR, "coarse_tol": fs.COARSE_TOL,
            "max_coarse": fs.MAX_COARSE, "max_iter": fs.MAX_ITER, "max_hops": fs.MAX_HOPS,
            "coarse_hops": fs.COARSE_HOPS, "damping_rule": [fs.DAMPING, fs.MIN_WEIGHT],
            "start": f"start_shape, heights x d / {fs.D_START:g} m",
            "coarse_side": fs.COARSE_SIDE, "coarse_axes": fs.COARSE_AXES, "axes": lf.MAP_AXES,
            "rtol": lf.FAMILY_RTOL, "state_step": lf.STATE_STEP, "min_state_intervals": fs.MIN_STATE_INTERVALS,
            "turbulent_steps": fs.TURBULENT_STEPS, "turbulent_realisations": tf.ITERATION_REALISATIONS,
            "turbulent_state_margin": fs.TURBULENT_STATE_MARGIN, "turbulent_e1_top_margin": tf.E1_TOP_MARGIN}


def _write_json(path: Path, doc) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(doc, indent=1))
    tmp.replace(path)


def des_from_preset(config, *, overrides: Mapping[str, Any] | None = None, seeds: int = 1, root_seed=None,
                    family_cache=None, out=None, progress: bool = True, rebuild: bool = False, **iteration):
    """Run the DES with feedback of an Algorithm 1 feedback preset (see the module docstring).

    ``iteration``: keyword arguments of :func:`~trajdb.studies.family_shape.self_consistent_family`
    (axes, tolerances), part of the cache key.  Returns the Dataset of
    :func:`~trajdb.simulate.des_feedback.simulate_des_feedback` (several seeds:
    :func:`~trajdb.simulate.des_feedback.combine_des_feedback`) with the provenance of the setup, the seeds,
    the family and the iteration; written to ``out`` (NetCDF) when given.
    """
    from trajdb.family import FAMILY_MANIFEST
    from trajdb.stochastic_family import STOCHASTIC_MANIFEST
    from trajdb.simulate.common import DEFAULT_ROOT_SEED, run_provenance, seed_sequences
    from trajdb.simulate.des_feedback import combine_des_feedback, simulate_des_feedback
    from trajdb.studies.family_shape import preset_levels, self_consistent_family, start_shape
    from trajdb.studies.turbulent_family import open_preset_family

    cfg = check_preset(config, overrides)
    root_seed = DEFAULT_ROOT_SEED if root_seed is None else root_seed
    seqs = seed_sequences(root_seed, seeds)
    root = Path(family_cache) if family_cache is not None else default_family_cache()
    if root is None:
        raise ValueError("the trajdb cache is off (TRAJDB_CACHE_DIR=none): give the wind families a folder "
                         "(--family-cache DIR)")
    ustar = float(cfg.flow.ustar)
    record = _record_path(root, cfg, root_seed, {**_iteration_defaults(cfg), **iteration})
    t0 = time.perf_counter()
    doc = None
    if record.is_file() and not rebuild:
        try:
            doc = json.loads(record.read_text())
            if not any((root / doc["family"] / m).is_file() for m in (FAMILY_MANIFEST, STOCHASTIC_MANIFEST)):
                doc = None
        except (OSError, ValueError, KeyError):
            doc = None  # damaged or its family removed: iterate again
    runs = []
    reused = doc is not None
    if doc is None:
        entropy = root_seed.entropy if isinstance(root_seed, np.random.SeedSequence) else int(root_seed)
        if iteration.get("start") is None:
            lo, hi = cfg.bed.bounds()
            iteration = {**iteration, "start": start_shape(preset_levels(cfg)[0], ustar, 0.5 * (lo + hi))}
        folder, last, history = self_consistent_family(config, ustar, root, overrides=overrides, seed=entropy,
                                                       des_seed=seqs[0], progress=progress, **iteration)
        doc = {"family": folder.name, "history": history, "converged": int(history[-1]["converged"]),
               "setup_name": cfg.name, "ustar": ustar}
        _write_json(record, doc)
        runs.append(last)
    t_family = time.perf_counter() - t0
    folder = root / doc["family"]
    model, setup = open_preset_family(config, folder, ustar=ustar, overrides=overrides)
    for k, seq in enumerate(seqs[len(runs):], start=len(runs)):
        if callable(progress):
            progress(f"DES with feedback: seed {k + 1} of {len(seqs)}")
        runs.append(simulate_des_feedback(setup, model, np.random.default_rng(seq)))
    ds = combine_des_feedback(runs)
    ds.attrs["n_without_impact"] = int(sum(r.attrs["n_without_impact"] for r in runs))  # over the seeds
    hist = doc["history"]
    ds.attrs.update(run_provenance(cfg, model, root_seed, len(seqs)))
    ds.attrs.update({
        "preset_algorithm": "saltation (Algorithm 1 preset, run on the DES path with feedback)",
        "des_setup_toml": setup.toml, "family_folder": str(folder), "family_reused": int(reused),
        "family_shape": "iterated to self-consistency on the DES (trajdb.studies.family_shape); no Algorithm 1 run",
        "shape_converged": int(doc["converged"]), "shape_iterations": len(hist),
        "shape_history": json.dumps([{k: v for k, v in h.items() if k != "folder"} for h in hist]),
        "shape_record": str(record), "wall_family_s": round(t_family, 3)})
    if out is not None:
        from trajdb.io import write_netcdf

        write_netcdf(ds, out, title=f"trajdb discrete-event simulation with wind feedback: {cfg.name} at "
                                    f"u* = {ustar:g} m/s")
    return ds
