"""Stochastic wind families: the turbulent impacts of every wind state of a family, for the DES with feedback.

A wind family (:class:`trajdb.family.WindFamily`) labels the mean winds of one (d, u*, z0) by the surface
friction velocity u*_s.  Under the Langevin model (:mod:`trajdb.turbulence`) a grain's impact is random;
a *stochastic wind family* holds, at every (e1, theta1, phi1) node and every state u*_s, the distribution
of the impact over ``M`` turbulent flights in that state's tabulated wind
(:meth:`~trajdb.family.WindFamily.profile`; the fluctuations scaled by the local u* of that profile, as
:mod:`trajdb.turbulence` does for any tabulated wind), in the form of :mod:`trajdb.stochastic_db`:

* each node is reduced by :func:`trajdb.stochastic_db.node_realisations` (quantile functions of the seven
  vacuum-scaled channels and their empirical copula), node i of the stacked grid (flat C-order index over
  (e1, theta1, phi1, d, u*_s, z0)) flying from ``SeedSequence(seed, spawn_key=(i,))``
  (:func:`~trajdb.stochastic_db.node_seed`): its numbers depend on the seed and its index alone, never on
  ``workers``; the first flights of every node of a state go to the compiled kernel in one call, each node drawing
  from its own Generator (:func:`_first_flights`: the same numbers as a call a node);
* the states are stacked on the ``ustar`` axis of a stochastic database (its values: the u*_s), so the
  file *is* a stochastic database (layout ``trajdb-stochastic-database-1``) whose u* axis is the state, and
  :class:`~trajdb.stochastic_lookup.StochasticLookup` interpolates the quantile functions over u*_s exactly
  as over the other axes (the displacement interpolation of distributions);
* its ``center`` group is the deterministic family (:func:`trajdb.family.family_tables`, the mean wind,
  adaptive flights) on finer axes and twice as many states (:func:`center_family`): the control variate of
  the lookup's step 4;
* nodes whose flight the settings' rule would resolve too coarsely fly with :data:`FINE_RULE`
  (:func:`node_settings`), and a node some of whose realisations did not land (a Newmark flight of too few
  steps: grazing launches of coarse grains, or light grains the turbulence brings down early) flies again from
  its own seed with every step halved, up to :data:`REFINE_TRIES` times (measured at the flux map's held-out
  cells: grains given no impact by the DES 2.5 % -> 0 at 500 um, 0.07 % -> 0 at 150 um, u* = 0.7 m/s).

:func:`stochastic_family_lookup` builds it in memory and writes it once into a folder (one NetCDF file,
:data:`STOCHASTIC_FAMILY_FILE`, then the manifest :data:`STOCHASTIC_MANIFEST`: a folder with a manifest is
complete), or opens the folder's; :class:`StochasticFamilyLookup` draws one impact per (query, Generator)
at the current state, moved by :meth:`~StochasticFamilyLookup.set_wind_state` like
:class:`~trajdb.family.FamilyLookup`.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from trajdb.family import FamilyStates, WindFamily, family_folder, family_tables
from trajdb.grid import AXES, GridSpec
from trajdb.stochastic_db import (CHANNELS, PHI_ZERO_FLOWN, STOCHASTIC_LAYOUT, StochasticSettings, check_center,
                                  empty_block, node_realisations, node_seed)

__all__ = ["STOCHASTIC_FAMILY_FILE", "STOCHASTIC_MANIFEST", "stochastic_family_tables", "stochastic_family_folder",
           "stochastic_family_lookup", "StochasticFamilyLookup", "is_stochastic_family", "FAMILY_SETTINGS"]

#: Relative tolerance of the center's adaptive flights (trajdb.studies.lookup_feedback.FAMILY_RTOL's value).
CENTER_RTOL = 1e-6
STOCHASTIC_FAMILY_FILE = "stochastic_family.nc"
STOCHASTIC_MANIFEST = "stochastic_family.json"
STOCHASTIC_FAMILY_LAYOUT = "trajdb-stochastic-wind-family-1"

#: The default settings of a stochastic family: the stochastic database's Newmark rule
#: (pipelines/stochastic.toml) with its lower energy edge moved to 1e-12 J (the splash ejects grains far below
#: the stochastic database's 1e-9 J; a flight of 1e-12 J lasts ~2 ms, 100 steps of 2e-5 s), and M = 100
#: realisations.  M measured (242 um, u* = 0.4 m/s, states 0.2 / 0.3 / 0.4, a 4 x 4 x 2 grid over 1e-9-3e-8 J,
#: 30-60 and 0-45 degree with its center; 10 random off-node ejections and states, 1000 lookup draws against 1000
#: direct turbulent flights, 7 outputs, two-sample KS at alpha 0.01): pass rate 0.61 / 0.66 / 0.80 at M = 50 /
#: 100 / 250 (the stochastic database: 0.80 / 0.87 at M = 100 / 250 on its grid), mean e0 -0.8 / -0.5 / -0.5 %
#: of direct: a node's M flights are its table's only sample, so a small M fails a test of 1000 draws at a node
#: while the means the DES sums over many nodes move by well under 1 %.  The build cost is linear in M.
FAMILY_SETTINGS = {"realisations": 100, "levels": 65, "seed": 0, "t_max": 20.0,
                   "rule": {"e_axis": "log10", "e_min": 1e-12, "e_max": 1e-5, "dt_dmin_emin": 2e-5,
                            "dt_dmin_emax": 1e-3, "dt_dmax_emin": 2e-6, "dt_dmax_emax": 1e-4}}


#: A node whose drag-free flight is shorter than :data:`MIN_NODE_STEPS` steps of the settings' rule flies with
#: :data:`FINE_RULE`: the rule of ``settings``, linear in log10(e1), gives a slow grazing hop (4e-9 J at 88
#: degree: 5 ms) fewer than the 10 steps a flight needs, and 16 % of the launches of the DES at 242 um, u* = 0.41
#: m/s are flatter than 85 degree (flown at 85 without such nodes, the DES's Q was 1.11-1.17x Algorithm 1's at
#: three u*).  Linear in e1, it gives every flight up to 89.5 degree from 1e-11 J up >= 10 steps; the flights it
#: takes are short, so it costs little.
MIN_NODE_STEPS = 20
FINE_RULE = {"e_axis": "linear", "e_min": 1e-11, "e_max": 1e-7, "dt_dmin_emin": 5e-6, "dt_dmin_emax": 5e-4,
             "dt_dmax_emin": 5e-7, "dt_dmax_emax": 5e-5}


def node_settings(settings: StochasticSettings, e1: float, theta1: float, d: float, physics) -> StochasticSettings:
    """The settings a node (e1 [J], theta1 [degree], d [m]) flies with: ``settings``, or, where its drag-free
    flight lasts under :data:`MIN_NODE_STEPS` steps of their rule, the same with :data:`FINE_RULE`."""
    import dataclasses

    from trajdb.integrators.newmark import TimeStepRule
    from trajdb.stochastic_db import vacuum_scales

    tvac = float(vacuum_scales(e1, theta1, d, physics)[0])
    if tvac >= MIN_NODE_STEPS * float(settings.rule(d, e1)):
        return settings
    return dataclasses.replace(settings, rule=TimeStepRule(**FINE_RULE))


def _state_nodes(args):
    """The statistics of every (e1, theta1, phi1) node of state ``s`` (runs in a worker process): every node's
    first flights in one compiled call (:func:`_first_flights`), a node not whole flown again alone with halved
    steps (:data:`REFINE_TRIES`)."""
    family, settings, axes, s = args
    ne, nt, npf = (len(axes[k]) for k in ("e1", "theta1", "phi1"))
    ns = family.states.size
    out = {**empty_block((ne, nt, npf), settings), "steps": 0}
    wind = family.profile(family.states[s])
    first = {(a, b): node_settings(settings, axes["e1"][a], axes["theta1"][b], family.d, family.physics)
             for a in range(ne) for b in range(nt)}
    cells = [(a, b, c) for a in range(ne) for b in range(nt) for c in range(npf)]
    index = [int(np.ravel_multi_index((a, b, c, 0, s, 0), (ne, nt, npf, 1, ns, 1))) for a, b, c in cells]
    nodes = _first_flights(family, settings, axes, cells, index, [first[a, b] for a, b, _ in cells], wind)
    for (a, b, c), idx, node in zip(cells, index, nodes):
        out["steps"] += node["steps"]
        node_st = first[a, b]
        for _ in range(REFINE_TRIES):  # a node not whole flies again with half the step, from its seed
            if node["status"] == 0:
                break
            node_st = halved(node_st)
            rng = np.random.Generator(np.random.PCG64(node_seed(settings.seed, idx)))
            node = node_realisations(axes["e1"][a], axes["theta1"][b], axes["phi1"][c], family.d, family.ustar,
                                     family.z0, node_st, family.physics, rng, wind=wind)
            out["steps"] += node["steps"]
        for k in ("quantile", "rank", "n_landed", "status"):
            out[k][a, b, c] = node[k]
    return out


def _first_flights(family, settings, axes, cells, index, node_sets, wind) -> list[dict]:
    """:func:`trajdb.stochastic_db.node_realisations` of the nodes ``cells`` ((a, b, c) indices into ``axes``; node
    ``index[k]`` flying from its own seed, :func:`~trajdb.stochastic_db.node_seed`, with the settings
    ``node_sets[k]``) in ``wind``, their flights in one compiled call
    (:func:`trajdb.trajectory.integrate_state` with one Generator a node: each node's M flights draw from its
    own): the same numbers to the bit as one call per node (``tests/test_stochastic_family.py``),
    without a node's Python overhead (~1 ms, as much as the flights of a node at M = 30)."""
    from trajdb.kinematics import ejection_velocity
    from trajdb.physics import particle_mass
    from trajdb.stochastic_db import node_record, to_scaled
    from trajdb.trajectory import _output_arrays, integrate_state

    m, n = int(settings.realisations), len(cells)
    ph = family.physics
    integ = [st.integrator for st in node_sets]
    if len({(i.t_max, i.max_steps, i.method) for i in integ}) != 1:
        raise ValueError("_first_flights: the nodes' integrators differ in more than their time-step rule")
    e1 = np.repeat([float(axes["e1"][a]) for a, _, _ in cells], m)
    th = np.repeat([float(axes["theta1"][b]) for _, b, _ in cells], m)
    pf = np.repeat([float(v) if v != 0.0 else PHI_ZERO_FLOWN for v in (axes["phi1"][c] for _, _, c in cells)], m)
    d = np.full(e1.size, float(family.d))
    mass = particle_mass(d, ph)
    state = np.zeros((e1.size, 6))
    state[:, 3], state[:, 4], state[:, 5] = ejection_velocity(e1, th, pf, mass)
    dt = np.concatenate([i.time_steps(d[k * m:(k + 1) * m], e1[k * m:(k + 1) * m]) for k, i in enumerate(integ)])
    rngs = [np.random.Generator(np.random.PCG64(node_seed(settings.seed, idx))) for idx in index]
    raw = integrate_state(state, d, np.full(e1.size, float(family.ustar)), np.full(e1.size, family.z0),
                          integrator=integ[0], physics=ph, wind=wind, turbulence=settings.turbulence, rng=rngs, dt=dt)
    res = _output_arrays(raw, mass)
    ch = to_scaled(res, e1, th, d, ph)
    landed = (res["status"] == 0).reshape(n, m)
    steps = raw[:, 8].reshape(n, m)
    return [node_record(lambda k=k: ch[:, k * m:(k + 1) * m], landed[k], steps[k], settings) for k in range(n)]


#: How many times a node some of whose realisations did not land flies again, each time with half the step.
REFINE_TRIES = 3


def halved(settings: StochasticSettings) -> StochasticSettings:
    """``settings`` with every time step of its rule halved."""
    import dataclasses

    r = settings.rule
    return dataclasses.replace(settings, rule=dataclasses.replace(
        r, dt_dmin_emin=r.dt_dmin_emin / 2, dt_dmin_emax=r.dt_dmin_emax / 2, dt_dmax_emin=r.dt_dmax_emin / 2,
        dt_dmax_emax=r.dt_dmax_emax / 2))


def stochastic_family_tables(family: WindFamily, settings: StochasticSettings, *, e1, theta1, phi1,
                             center_axes=None, workers: int = 1, center_states: int = 2):
    """(stochastic tables, center tables) of ``family``: the stochastic database of its states over the
    (e1 [J], theta1, phi1 [degree]) axes stacked on ``ustar`` (= u*_s), and the deterministic family over
    ``center_axes`` (default: the same axes) with ``settings``' integrator, on the family's states with every
    interval cut into ``center_states`` (:func:`center_family`).  ``workers`` > 1 integrates the states in that
    many processes (the same numbers)."""
    import xarray as xr

    from trajdb.physics import particle_mass
    from trajdb.trajectory import VARIABLE_ATTRS, check_physical, wind_attrs

    axes = {"e1": tuple(float(v) for v in e1), "theta1": tuple(float(v) for v in theta1),
            "phi1": tuple(float(v) for v in phi1)}
    center_axes = {k: tuple(float(x) for x in v) for k, v in (center_axes or axes).items()}
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers = {workers!r} must be an integer >= 1")
    spec = GridSpec(**axes, d=(family.d,), ustar=(family.ustar,), z0=(family.z0,), name="stochastic_wind_family")
    cspec = GridSpec(**center_axes, d=(family.d,), ustar=(family.ustar,), z0=(family.z0,), name="center")
    check_center(spec, cspec)
    e, th = np.meshgrid(spec.axis("e1"), spec.axis("theta1"), indexing="ij")
    check_physical(e, th, np.full(e.shape, family.d), particle_mass(np.full(e.shape, family.d), family.physics),
                   settings.integrator, family.physics.g)  # every flight >= 10 steps, before any work
    t0 = time.perf_counter()
    jobs = [(family, settings, axes, s) for s in range(family.states.size)]
    if workers > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=mp.get_context("fork")) as pool:
            blocks = list(pool.map(_state_nodes, jobs))
    else:
        blocks = [_state_nodes(j) for j in jobs]
    seconds = time.perf_counter() - t0
    extra = {"quantile": ("channel", "level"), "rank": ("realisation", "channel")}
    data = {}
    for k in ("quantile", "rank", "n_landed", "status"):
        a = np.stack([b[k] for b in blocks], axis=3)  # (e1, theta1, phi1, state, ...)
        data[k] = (AXES + extra.get(k, ()), a[:, :, :, None, :, None])
    coords = {ax: (ax, np.asarray(family.states if ax == "ustar" else spec.axis(ax), np.float64),
                   VARIABLE_ATTRS[ax]) for ax in AXES}
    coords["level"] = ("level", settings.level_values, {"units": "1", "long_name": "probability level"})
    ds = xr.Dataset(data, coords=coords)
    ds.attrs.update({"trajdb_layout": STOCHASTIC_LAYOUT, "trajdb_family_layout": STOCHASTIC_FAMILY_LAYOUT,
                     "build_complete": 1, "n_nodes": int(spec.size * family.states.size),
                     "n_trajectories": int(spec.size * family.states.size * settings.realisations),
                     "n_nodes_not_landed": int(sum(np.count_nonzero(b["status"]) for b in blocks)),
                     "total_steps": int(sum(b["steps"] for b in blocks)), "build_seconds": round(seconds, 3),
                     **settings.attrs(), **family.physics.to_attrs(), **wind_attrs(family.profile(family.states[0])),
                     "stochastic_seed_rule": "node i (flat C-order index over (e1, theta1, phi1, d, u*_s, z0)) flies "
                                             "from Generator(PCG64(SeedSequence(stochastic_seed, spawn_key=(i,))))",
                     "grid_spec_toml": spec.to_toml(), "channels": " ".join(CHANNELS),
                     "phi1_zero_flown_degree": PHI_ZERO_FLOWN, "center_grid_toml": cspec.to_toml(),
                     "center_state_refinement": int(center_states), "center_integrator": f"adaptive, rtol {CENTER_RTOL}",
                     "fine_rule_below_steps": MIN_NODE_STEPS, "fine_rule": json.dumps(FINE_RULE),
                     "comment": "a stochastic wind family: the stochastic database of each state u*_s (the ustar "
                                "coordinate) in its tabulated wind, stacked (trajdb.stochastic_family)"})
    ds.encoding["source"] = "<in-memory stochastic family>"
    # the center: adaptive mean-wind flights (its interpolation error is what the lookup uses; Newmark's rule
    # cannot fly its grazing nodes)
    center = family_tables(center_family(family, center_states), **center_axes, rtol=CENTER_RTOL)
    return ds, center


def center_family(family: WindFamily, refine: int) -> WindFamily:
    """``family`` with every interval between its states cut into ``refine``: the center's states.  The
    quantile functions are interpolated linearly in u*_s between the family's states, and the impact is not
    linear in u*_s (measured, 242 um, u* = 0.4 m/s, states 0.2 / 0.3 / 0.4, e1 = 5e-9 J, theta1 = 45, phi1 =
    10 degree, 2000 draws against 1000 direct flights at u*_s = 0.25: the mean theta0 0.40 degree and e0 2.1 %
    low with the center on the family's own states, both within 1 SE at the states themselves); a center
    on finer states carries that curvature as it carries the curvature over the other axes."""
    import dataclasses

    st = family.states
    fine = np.concatenate([np.linspace(a, b, int(refine) + 1)[:-1] for a, b in zip(st[:-1], st[1:])] + [st[-1:]])
    return dataclasses.replace(family, states=fine)


def stochastic_family_folder(root, family: WindFamily, settings: StochasticSettings, axes, center_axes) -> Path:
    """Where the stochastic family of ``family`` with ``settings`` over ``axes`` (and its center over
    ``center_axes``) is kept under ``root``: :func:`trajdb.family.family_folder`'s name and digest, over
    everything it is built from, with ``_turbulent`` appended."""
    all_axes = {**axes, **{f"center_{k}": v for k, v in center_axes.items()}}
    how = json.dumps({"settings": settings.to_toml(), "fine_rule": [MIN_NODE_STEPS, FINE_RULE],
                      "refine_tries": REFINE_TRIES, "center_rtol": CENTER_RTOL})
    folder = family_folder(root, family, all_axes, how)
    return folder.with_name(folder.name + "_turbulent")


def _write(family: WindFamily, settings: StochasticSettings, tables, center, folder: Path) -> None:
    from trajdb.io import NETCDF_LOCK, write_netcdf

    folder.mkdir(parents=True, exist_ok=True)
    path = folder / STOCHASTIC_FAMILY_FILE
    enc = {k: {"zlib": True, "complevel": 1, "shuffle": True} for k in tables.data_vars}
    write_netcdf(tables, path, title="trajdb stochastic wind family", encoding=enc,
                 extra_attrs={"family_d_m": family.d, "family_ustar": family.ustar, "family_z0_m": family.z0,
                              "family_source": family.source})
    with NETCDF_LOCK:
        center.to_netcdf(path, mode="a", group="center", engine="netcdf4",
                         encoding={k: {"zlib": True, "complevel": 1} for k in center.data_vars})
    manifest = folder / STOCHASTIC_MANIFEST
    tmp = manifest.with_name(f".{manifest.name}.tmp")
    tmp.write_text(json.dumps({"family": family.to_json(), "stochastic_settings_toml": settings.to_toml()}, indent=1))
    tmp.replace(manifest)


def is_stochastic_family(folder) -> bool:
    """True for a folder holding a complete stochastic wind family (its manifest)."""
    return (Path(folder) / STOCHASTIC_MANIFEST).is_file()


def stochastic_family_lookup(family: WindFamily, folder, settings: StochasticSettings, *, e1, theta1, phi1,
                             center_axes=None, workers: int = 1, outside: str = "nan"):
    """The :class:`StochasticFamilyLookup` of ``family`` and True where ``folder`` held it already (opened from
    there); otherwise built in memory (:func:`stochastic_family_tables`), written once into ``folder`` and
    looked up from the tables in memory."""
    folder = Path(folder)
    if is_stochastic_family(folder):
        return StochasticFamilyLookup(folder, outside=outside), True
    tables, center = stochastic_family_tables(family, settings, e1=e1, theta1=theta1, phi1=phi1,
                                              center_axes=center_axes, workers=workers)
    _write(family, settings, tables, center, folder)
    return StochasticFamilyLookup(folder, outside=outside, tables=(tables, center)), False


class StochasticFamilyLookup(FamilyStates):
    """A stochastic :class:`~trajdb.trajectory.TrajectoryModel` over a stochastic wind family, at a state that
    can move: one random impact per (query, Generator) from
    :class:`~trajdb.stochastic_lookup.StochasticLookup` (its draw order: one block of uniforms per query) at
    u*_s = the current state.  Queries must be at the family's d, u* and z0.

    Parameters
    ----------
    folder : path
        Made by :func:`stochastic_family_lookup`.
    rng : numpy.random.Generator, optional
        The draws (a simulator binds its run's: :func:`trajdb.setup.common.bind_run_rng`).
    outside : {"nan", "raise"}
        Beyond the (e1, theta1, phi1) grid: status 3 and NaN, or ``ValueError``.
    theta_ceiling : bool
        True: a launch flatter than the grid's largest theta1 is flown at that edge (as the DES flies a launch
        steeper than the grid's smallest at its edge), counted in ``n_flattened``; False: ``outside`` applies.
    """

    #: its answers are random draws
    stochastic = True

    def __init__(self, folder, rng: np.random.Generator | None = None, outside: str = "nan", tables=None,
                 theta_ceiling: bool = True):
        from trajdb.stochastic_lookup import StochasticLookup

        self.path = str(folder)
        manifest = Path(folder) / STOCHASTIC_MANIFEST
        if not manifest.is_file():
            raise FileNotFoundError(f"{self.path!r} holds no stochastic wind family ({STOCHASTIC_MANIFEST} missing)")
        doc = json.loads(manifest.read_text())
        self.family = WindFamily.from_json(doc["family"])
        self.settings = StochasticSettings.from_toml(doc["stochastic_settings_toml"])
        self.turbulence = self.settings.turbulence
        if tables is not None:
            ds, center = tables
            ds.encoding["source"] = self.path
            self._lookup = StochasticLookup(ds, outside=outside, center=center)
        else:
            self._lookup = StochasticLookup(Path(folder) / STOCHASTIC_FAMILY_FILE, outside=outside)
        if not np.array_equal(self._lookup.axes["ustar"], self.family.states):
            raise ValueError(f"{self.path}: its states {self._lookup.axes['ustar'].tolist()} are not the manifest's "
                             f"{self.family.states.tolist()}")
        self._lookup.path = self.path
        if self._lookup.center is not None:
            # every query at one u*_s: the center would answer a large batch from its pre-interpolated table,
            # equal to rounding only; the general path keeps the draws the same to the bit whatever the batching
            self._lookup.center._auto_fixed_min = math.inf
        self.rng = rng
        self.theta_ceiling, self.n_flattened = bool(theta_ceiling), 0
        self.ustar_surface = float(self.family.states[-1])

    def impact_arrays(self, e1, theta1, phi1, d, ustar, z0, fields=None, rng=None) -> dict[str, np.ndarray]:
        """One random impact per query at the current wind state (every output, whatever ``fields``)."""
        self._check_flow(ustar)
        n = np.size(e1)
        if self.theta_ceiling:  # a launch flatter than the grid is flown at its edge
            top = float(self._lookup.axes["theta1"][-1])
            flat = np.asarray(theta1, float) > top
            self.n_flattened += int(np.count_nonzero(flat))
            theta1 = np.where(flat, top, theta1)
        return self._lookup.impact_arrays(e1, theta1, phi1, d, np.full(n, self.ustar_surface), z0,
                                          rng=rng if rng is not None else self.rng)

    def impact(self, e1, theta1, phi1, d, ustar, z0, rng=None):
        return super().impact(e1, theta1, phi1, d, ustar, z0, rng=rng)

    def kernel_grid(self, ustar):
        """The center's packed grid as :meth:`trajdb.family.FamilyLookup.kernel_grid` gives a family's (the
        compiled DES with feedback composes the draws with it, :meth:`stochastic_kernel_tables`); None
        without a center, where the center's table is not one packed grid, or with ``outside="raise"`` (the
        compiled draws answer a query outside the grid with status 3, as ``outside="nan"`` does)."""
        self._check_flow(ustar)
        c = self._lookup.center
        if c is None or getattr(c, "_parts", None) is not None or self._lookup.outside != "nan":
            return None
        return (c._phi_mirror, c._ip, c._fp, c._axis, c._bins, c._table, c._act, math.inf,
                float(self.family.states[0]), float(self.family.states[-1]))

    def stochastic_kernel_tables(self):
        """(the stochastic table as :func:`trajdb.stochastic_kernels.draw_at_state` takes it, the largest theta1
        [degree] a launch is flown at: the grid's edge with ``theta_ceiling``, else 90)."""
        top = float(self._lookup.axes["theta1"][-1]) if self.theta_ceiling else 90.0
        return self._lookup.kernel_tables(), top

    def ranges(self) -> dict[str, tuple[float, float]]:
        r = self._lookup.ranges()
        if self.theta_ceiling:
            r["theta1"] = (r["theta1"][0], 90.0)
        r["ustar"] = (self.family.ustar, self.family.ustar)  # the state axis is internal
        return r

    def describe(self) -> dict[str, str]:
        return {**self._family_attrs("StochasticFamilyLookup"),
                "stochastic_realisations": str(self.settings.realisations),
                **{k: str(v) for k, v in self.turbulence.attrs().items()}}

    def __repr__(self):
        return (f"StochasticFamilyLookup({self.path!r}, {self.family.states.size} states, u*_s = "
                f"{self.ustar_surface:g}, M = {self.settings.realisations})")
