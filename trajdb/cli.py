"""The ``trajdb`` command line: thin wrappers that parse, call the library, print.

Bad input prints one line ``trajdb: error: ...`` and exits with code 2,
without a traceback.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import re
import sys

__all__ = ["main"]


class UsageError(Exception):
    """A bad argument: reported in one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # let "--e1 -1e-7" reach the range check instead of looking like an option
        self._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|nan)$")

    def error(self, message):  # one line, exit 2 (argparse prints usage + error otherwise)
        raise UsageError(message)


def _int_at_least(lo: int):
    """An argparse type: an integer >= lo (argparse names the option in its message)."""
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer >= {lo}, got {text!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"must be an integer >= {lo}, got {v}")
        return v
    parse.__name__ = f"integer >= {lo}"
    return parse


SEED = _int_at_least(0)
COUNT = _int_at_least(1)


def _check_out(args, attr: str = "out", option: str = "--out", suffixes=(".nc",)):
    """The one output policy: a file with the right suffix, refused if it exists unless --overwrite."""
    from trajdb.io import check_output_path

    path = getattr(args, attr)
    if path is not None:
        check_output_path(path, option, suffixes, overwrite=getattr(args, "overwrite", False))
    return path


def _add_overwrite(p):
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")


def _add_ejection_args(p):
    p.add_argument("--e1", type=float, required=True, help="ejection energy [J]")
    p.add_argument("--theta1", type=float, required=True, help="ejection angle from the vertical [degree]")
    p.add_argument("--phi1", type=float, required=True, help="ejection angle from the wind [degree]")
    p.add_argument("--d", type=float, required=True, help="grain diameter [m]")
    p.add_argument("--ustar", type=float, required=True, help="shear velocity [m/s]")
    p.add_argument("--z0", type=float, required=True, help="roughness length [m]")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")


def _print_result(ds, as_json):
    names = [k for k in ("e0", "theta0", "phi0", "t_impact", "x_impact", "y_impact", "z_max", "status")
             if k in ds]
    values = {}
    for k in names:
        v = ds[k].values.item()
        values[k] = int(v) if k == "status" else (None if isinstance(v, float) and math.isnan(v) else float(v))
    if as_json:
        print(json.dumps(values))
    else:
        for k in names:
            units = ds[k].attrs.get("units", "")
            if k == "status":  # say what it means
                a = ds[k].attrs
                meanings = dict(zip((int(v) for v in a.get("flag_values", [])), a.get("flag_meanings", "").split()))
                units = meanings.get(values[k], "")
            print(f"{k:9s} {values[k]!s:>24s} {units}")


def _cmd_integrate(args):
    from trajdb.trajectory import integrate, trajectory_path

    _check_out(args, "path_out", "--path-out")
    kw = {"method": args.method, "t_max": args.t_max}
    if args.method == "newmark":
        if args.rtol is not None:
            raise UsageError("--rtol is for --method adaptive; newmark takes --dt or --rule")
        if args.dt is not None:
            if args.rule is not None:
                raise UsageError("give --dt (a fixed time step) or --rule (the Table 2.2 rule), not both")
            kw["dt"] = args.dt
        kw["rule"] = args.rule or "linear"
    else:
        if args.dt is not None or args.rule is not None:
            raise UsageError(f"--{'dt' if args.dt is not None else 'rule'} is for --method newmark; "
                             "adaptive takes --rtol")
        if args.rtol is not None:
            kw["rtol"] = args.rtol
    ej = dict(e1=args.e1, theta1=args.theta1, phi1=args.phi1, d=args.d, ustar=args.ustar, z0=args.z0)
    ds = integrate(**ej, **kw)
    _print_result(ds, args.json)
    if args.path_out:
        from trajdb.io import write_netcdf

        path = trajectory_path(**ej, **kw)
        write_netcdf(path, args.path_out, title="trajdb trajectory path",
                     extra_attrs={"command": " ".join(sys.argv)})


def _cmd_build(args):
    import gc

    from trajdb.database import build_database
    from trajdb.grid import load_grid

    _check_out(args)
    spec = load_grid(args.grid)
    kw = {"method": args.method}
    if args.method == "newmark":
        kw["rule"] = args.rule
    if args.t_max is not None:
        kw["t_max"] = args.t_max
    if args.worker_timeout is not None and not args.worker_timeout > 0:
        raise UsageError(f"--worker-timeout = {args.worker_timeout} must be > 0 seconds")
    out = build_database(spec, args.out, scheduler=args.scheduler, workers=args.workers,
                         progress=not args.quiet, overwrite=args.overwrite, worker_timeout=args.worker_timeout,
                         dashboard=args.dashboard, **kw)
    if not args.quiet:
        print(f"wrote {out} ({spec.describe()})")
    # The interpreter's shutdown garbage collections walk every object numba, xarray and pandas made: ~0.2 s
    # of a 4.5 s build.  Collect once now and exempt what survives (frozen objects stay alive until exit).
    gc.collect()
    gc.freeze()


def _read_points_csv(path):
    """The columns e1..z0 of a CSV file, or a one-line error naming the file, the row and the column."""
    import csv

    import numpy as np

    names = ("e1", "theta1", "phi1", "d", "ustar", "z0")
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
    except IsADirectoryError:
        raise UsageError(f"--in {path!r} is a directory, not a CSV file") from None
    except FileNotFoundError:
        raise FileNotFoundError(f"--in {path!r} does not exist") from None
    except UnicodeDecodeError:
        raise UsageError(f"--in {path!r} is not a text (CSV) file") from None
    if not rows:
        raise UsageError(f"--in {path}: the file is empty; it needs a header {','.join(names)} and one row per point")
    header = [h.strip() for h in rows[0]]
    missing = [n for n in names if n not in header]
    if missing:
        raise UsageError(f"--in {path}: missing column(s) {missing}; the header needs {', '.join(names)}")
    if len(rows) == 1:
        raise UsageError(f"--in {path}: a header but no rows of points")
    cols = {n: header.index(n) for n in names}
    out = {n: np.empty(len(rows) - 1) for n in names}
    for i, row in enumerate(rows[1:]):
        line = i + 2  # 1-based, the header is line 1
        if len(row) != len(header):
            raise UsageError(f"--in {path}, line {line}: {len(row)} cells, the header has {len(header)}")
        for n, j in cols.items():
            try:
                out[n][i] = float(row[j])
            except ValueError:
                raise UsageError(f"--in {path}, line {line}, column {n}: {row[j].strip()!r} is not a number") from None
            if not np.isfinite(out[n][i]):
                raise UsageError(f"--in {path}, line {line}, column {n}: {row[j].strip()!r} is not a finite number")
    return out


def _cmd_query(args):
    from trajdb.surrogate import TrajectoryLookup

    from pathlib import Path

    if Path(args.database).is_dir():
        raise UsageError(f"--database {args.database!r} is a directory; give the trajectory database file (.nc)")
    if args.infile:
        if any(getattr(args, k) is not None for k in ("e1", "theta1", "phi1", "d", "ustar", "z0")):
            raise UsageError("give either --in FILE or the single-point options, not both")
        if not args.out:
            raise UsageError("--in needs --out (a .csv or .nc file)")
        _check_out(args, suffixes=(".csv", ".nc"))
        pts = _read_points_csv(args.infile)
    elif args.out:
        raise UsageError("--out is for --in FILE (many points); a single point prints its result")
    lookup = TrajectoryLookup(args.database, outside=args.outside)
    if args.infile:
        ds = lookup.impact(**pts)
        if args.out.endswith(".nc"):
            from trajdb.io import write_netcdf

            write_netcdf(ds, args.out, title="trajdb lookup query",
                         extra_attrs={"database": args.database, "outside": args.outside})
        elif args.out.endswith(".csv"):
            import numpy as np

            from trajdb.io import atomic_path

            cols = ["e1", "theta1", "phi1", "d", "ustar", "z0", "e0", "theta0", "phi0", "t_impact",
                    "x_impact", "y_impact", "z_max", "status"]
            from trajdb.io import output_error

            table = np.column_stack([ds[c].values.ravel() for c in cols])
            tmp = atomic_path(args.out)
            try:
                np.savetxt(tmp, table, delimiter=",", header=",".join(cols), comments="", fmt="%.17g")
                import os

                os.replace(tmp, args.out)
            except OSError as exc:
                raise output_error(args.out, exc) from None
            finally:
                if tmp.exists():
                    tmp.unlink()
        return
    missing = [k for k in ("e1", "theta1", "phi1", "d", "ustar", "z0") if getattr(args, k) is None]
    if missing:
        raise UsageError(f"missing --{', --'.join(missing)} (or use --in FILE)")
    ds = lookup.impact(args.e1, args.theta1, args.phi1, args.d, args.ustar, args.z0)
    _print_result(ds, args.json)


#: Memory of one point of `trajdb validate` (inputs, lookup and integration results, error table), an estimate.
_VALIDATE_BYTES_PER_POINT = 8 * 120


def _cmd_validate(args):
    import numpy as np

    from trajdb.surrogate import TrajectoryLookup
    from trajdb.reports.validation import write_report
    from trajdb.validation import errors_markdown, summarize_errors, validate_lookup

    from trajdb.checks import check_memory

    check_memory(args.n * _VALIDATE_BYTES_PER_POINT, f"--n {args.n}: {args.n:,} random ejections",
                 "use a smaller --n")
    lookup = TrajectoryLookup(args.database)
    ds = validate_lookup(lookup, args.n, np.random.default_rng(args.seed))
    print(errors_markdown(summarize_errors(ds)), end="")
    files = write_report(ds, args.out_dir)
    print("wrote " + ", ".join(str(f) for f in files))


def _cmd_figures(args):
    from pathlib import Path

    import matplotlib

    from trajdb.paths import DEFAULT_DATABASE, TABLE21_DATABASE

    matplotlib.use("Agg")
    out = Path(args.out or f"figures/{args.chapter}")
    for option, folder in (("--out", out), ("--families", args.families)):
        if folder is not None and Path(folder).exists() and not Path(folder).is_dir():
            raise UsageError(f"{option} {folder}: is a file, not a folder")
    if args.chapter == "chapter2":
        from trajdb.reports.chapter2 import make_chapter2

        files = make_chapter2(args.database or TABLE21_DATABASE, out, formats=tuple(args.format or ["png"]))
    elif args.chapter == "chapter4":
        import numpy as np

        from trajdb.reports.chapter4 import make_chapter4

        files = make_chapter4(out, rng=None if args.seed is None else np.random.default_rng(args.seed))
    elif args.chapter == "chapter5":  # Algorithm 1 (Figs. 5.1-5.17), then Algorithms 2-3 (Figs. 5.18-5.22)
        from trajdb.reports.chapter5 import make_chapter5_salt, make_chapter5_sim

        from trajdb.database import open_database
        from trajdb.paths import resolve_database

        database = resolve_database(args.database or DEFAULT_DATABASE, "--database")
        open_database(database).close()  # a bad database is reported before the Algorithm 1 runs, not after
        files = make_chapter5_salt(out, quick=args.quick, progress=not args.quiet)
        files += make_chapter5_sim(out, database=database, quick=args.quick)
    elif args.chapter == "feedback":  # wind feedback: steady states over u*
        from trajdb.reports.feedback import make_feedback

        files = make_feedback(out, workers=args.workers, quick=args.quick, progress=not args.quiet,
                              family_root=args.families)
    elif args.chapter == "map":  # Algorithm 3 over (alpha_sup, e_min), on a local cluster
        from trajdb.reports.maps import make_map

        files = make_map(out, database=args.database, workers=args.workers, quick=args.quick,
                         progress=not args.quiet)
    elif args.chapter == "fluxmap":  # Q over (u*, d) on the DES path with feedback, on a local cluster
        from trajdb.reports.maps import make_flux_map

        files = make_flux_map(out, workers=args.workers, quick=args.quick, progress=not args.quiet,
                              family_root=args.families, seed=0 if args.seed is None else args.seed)
    elif args.chapter == "impact":  # impact models against measured impacts (the calibration)
        from trajdb.reports.impact import make_impact

        files = make_impact(out, args.measurements)
    else:  # validation: Q(u*) and zq against measurements
        from trajdb.reports.validation import make_validation

        files = make_validation(out, args.measurements, args.config, workers=args.workers, quick=args.quick,
                                progress=not args.quiet)
    for f in files:
        print(f)


def _cmd_calibrate_impact(args):
    from pathlib import Path

    from trajdb.calibration import (DEFAULT_FREE, DEFAULT_START, calibrate, load_impact_observations,
                                    select_observations, write_preset)
    from trajdb.io import read_toml, write_text

    def names(text):
        return None if text is None else [t.strip() for t in text.split(",") if t.strip()]

    _check_out(args, suffixes=(".toml",))
    if args.report is None:
        args.report = str(Path(args.out).with_suffix(".md"))
    _check_out(args, "report", "--report", suffixes=(".md",))
    start = DEFAULT_START.get(args.model, {})
    if args.start is not None:
        doc = read_toml(args.start)
        start = dict(doc.get("impact", doc))
        kind = start.pop("model", "thesis")
        if kind != args.model:
            raise UsageError(f"--start {args.start}: its [impact] model = {kind!r} is not --model {args.model!r}")
    obs = select_observations(load_impact_observations(args.measurements), sources=names(args.sources),
                              quantities=names(args.quantities), max_angle=args.max_angle)
    if not obs:
        raise UsageError("no impact observations left after --sources/--quantities/--max-angle")
    free = names(args.free) or list(DEFAULT_FREE[args.model])
    result = calibrate(args.model, obs, free, fixed=start, n_monte_carlo=args.n)
    out = Path(args.out)
    note = "trajdb calibrate-impact " + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in (
        ("model", args.model), ("free", ",".join(free)), ("sources", args.sources), ("quantities", args.quantities),
        ("max_angle", args.max_angle)) if v is not None)
    write_preset(result, out, note=note)
    report = Path(args.report)
    write_text(report, f"<!-- {note} -->\n" + result.markdown())
    print(result.markdown().split("\n\n| source")[0])
    print(f"wrote {out}, {report}")


def _cmd_sweep(args):
    from pathlib import Path

    from trajdb.setup import load_sweep, parse_assignments
    from trajdb.studies.sweep import run_sweep

    if args.worker_timeout is not None and not args.worker_timeout > 0:
        raise UsageError(f"--worker-timeout = {args.worker_timeout} must be > 0 seconds")
    sw = load_sweep(args.config, parse_assignments(args.set) or None)
    out = None if args.out is None else Path(args.out) / f"{sw.name}.nc"  # run_sweep checks it before any work
    res = run_sweep(sw, seeds=args.seeds, root_seed=args.seed, out=out, per_run=args.per_run,
                    scheduler=args.scheduler, workers=args.workers, database=args.database, progress=not args.quiet,
                    overwrite=args.overwrite, worker_timeout=args.worker_timeout)
    ds = res.dataset
    print(f"sweep {sw.name}: {ds.sizes['case']} cases x {args.seeds} seed(s), {res.n_tasks_run} runs computed in "
          f"{res.wall_s:.1f} s ({res.n_tasks_run / max(res.wall_s, 1e-9):.3g} runs/s)")
    keys = [k for k in ("mean_N_mean", "N_in_mean", "f_in_mean", "f_out_mean", "Q_mean", "saltation_height_mean",
                        "steady_state_mean") if k in ds]
    if keys:
        print("| case | label | " + " | ".join(k.removesuffix("_mean") for k in keys) + " |")
        print("|---|---|" + "---|" * len(keys))
        for i in range(ds.sizes["case"]):
            print(f"| {i} | {ds['case_label'].values[i]} | " + " | ".join(f"{float(ds[k][i]):.4g}" for k in keys)
                  + " |")
    if out is not None:
        print(f"wrote {out}")


def _cmd_presets(args):
    from trajdb.paths import presets_text

    print(presets_text())


def _check_runs(args):
    _check_out(args)


def _steady_text(ds) -> str:
    """"yes (t_final)" for one run; "2 of 3 seeds (stop: t_final x2, particle_cap x1)" for several."""
    a = ds.attrs
    n = int(a.get("n_seeds", 1))
    if n > 1:
        k = int(a.get("n_steady", n * int(a["steady_state"])))
        reasons = ""
        if "stop_reason" in ds:
            import collections

            counts = collections.Counter(str(r) for r in ds["stop_reason"].values.ravel())
            reasons = " (stop: " + ", ".join(f"{r} x{c}" for r, c in counts.items()) + ")"
        return f"{k} of {n} seeds{reasons}"
    reason = a.get("stop_reason", "")
    return ("yes" if int(a["steady_state"]) else "no") + (f" ({reason})" if reason else "")


def _cmd_saltation(args):
    from trajdb.setup import parse_assignments
    from trajdb.simulate.saltation import run_saltation

    _check_runs(args)
    if args.checkpoint_every is not None and args.checkpoint is None:
        raise UsageError("--checkpoint-every needs --checkpoint FILE")
    if args.checkpoint_every is not None and not args.checkpoint_every > 0:
        raise UsageError(f"--checkpoint-every = {args.checkpoint_every} must be > 0 seconds")
    if args.seeds > 1 and args.checkpoint is not None:
        raise UsageError(f"--checkpoint is for a single run; got --seeds {args.seeds}")
    ds = run_saltation(args.config, seed=args.seed or 0, out=args.out, checkpoint=args.checkpoint,
                       checkpoint_every=args.checkpoint_every, progress=not args.quiet,
                       max_particles=args.max_particles, overrides=parse_assignments(args.set) or None,
                       seeds=args.seeds, workers=args.workers)
    if ds is None:
        return
    a = ds.attrs
    what = f"mean over {a['n_seeds']} seeds: " if a.get("n_seeds", 1) > 1 else ""
    print(f"{what}Q = {a['Q']:.4g} kg m-1 s-1, saltation height = {a['saltation_height']:.4g} m, "
          f"steady state: {_steady_text(ds)}")
    if args.out:
        print(f"wrote {args.out}")


def _cmd_validate_sim(args):
    _check_out(args)
    if args.algorithm == "saltation":
        from trajdb.simulate.saltation.validation import run_validate_sim

        from trajdb.paths import preset_path

        ds = run_validate_sim(args.config or preset_path("table51.toml"), seed=args.seed or 0, out=args.out,
                              max_pairs=args.max_pairs, progress=not args.quiet)
        a = ds.attrs
        print(f"{a['n_pairs_compared']} of {a['n_pairs_recorded']} ejection -> impact pairs of Algorithm 1 "
              f"(dt = {a['algorithm1_dt_s']} s); errors: median |.| / p05 / p95")
        print("| comparison | e0 (relative) | theta0 [degree] | flight time (relative) |")
        print("|---|---|---|---|")
        labels = {"sim_model": "Algorithm 1 vs trajectory model", "sim_ref": "Algorithm 1 vs adaptive",
                  "model_ref": "trajectory model vs adaptive"}
        for c, label in labels.items():
            if f"{c}_e0_rel_median_abs" not in a:
                continue
            cells = [f"{a[f'{c}_{q}_median_abs']:.2e} / {a[f'{c}_{q}_p05']:.2e} / {a[f'{c}_{q}_p95']:.2e}"
                     for q in ("e0_rel", "theta0_abs", "t_flight_rel")]
            print(f"| {label} | " + " | ".join(cells) + " |")
        if args.out:
            print(f"wrote {args.out}")
    else:
        from trajdb.simulate.validation import run_validate_sim as run_validate_samplers
        from trajdb.simulate.validation import validation_markdown

        kw = {} if args.seed is None else {"root_seed": args.seed}
        ds = run_validate_samplers(args.algorithm, config=args.config, out=args.out, seeds=args.seeds,
                                   database=args.database, progress=not args.quiet, workers=args.workers, **kw)
        print(validation_markdown(ds), end="")
        if args.out:
            print(f"wrote {args.out}")


def _cmd_sampler(args):
    from trajdb.setup import parse_assignments
    from trajdb.simulate import DEFAULT_ROOT_SEED, run_des, run_genealogy

    _check_runs(args)
    overrides = parse_assignments(args.set)
    if args.direct:
        overrides["trajectory.model"] = "direct"
    fn = run_genealogy if args.command == "genealogy" else run_des
    ds = fn(args.config, seeds=args.seeds, out=args.out, database=args.database, workers=args.workers,
            root_seed=DEFAULT_ROOT_SEED if args.seed is None else args.seed, overrides=overrides or None)
    if args.command == "genealogy":
        import numpy as np

        n = ds["N"].values
        mean = n.mean(axis=0) if n.ndim > 1 else n
        print("mean N(g) over seeds: " + " ".join(f"{v:.4g}" for v in np.atleast_1d(mean)))
    else:
        a = ds.attrs
        print(f"mean N = {a['mean_N']:.4g}, N_in = {a['N_in']:.4g}, f_in = {a['f_in']:.4g} Hz, "
              f"f_out = {a['f_out']:.4g} Hz, N_in*f_in = {a['N_in'] * a['f_in']:.4g} Hz, steady state: "
              f"{_steady_text(ds)}")
    if args.out:
        print(f"wrote {args.out}")


def _add_run_args(p, preset: str, seed_help: str):
    """The options every simulator command takes: setup, overrides, seeds, workers, output, quiet."""
    from trajdb.paths import preset_path

    p.add_argument("--config", default=str(preset_path(preset)),
                   help=f"setup TOML or preset name (default {preset.removesuffix('.toml')}; "
                        "`trajdb presets` lists them)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a setup value, e.g. --set flow.ustar=0.6 (repeatable)")
    p.add_argument("--seeds", type=COUNT, default=1, help="independent runs (default 1)")
    p.add_argument("--seed", type=SEED, default=None, help=seed_help)
    p.add_argument("--workers", type=COUNT, default=1, help="processes for several seeds (results do not change)")
    p.add_argument("--out", default=None, help="output NetCDF file")
    _add_overwrite(p)
    p.add_argument("--quiet", action="store_true", help="no progress output")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="trajdb", description="Trajectories of windblown sand grains.")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress at INFO level")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    pi = sub.add_parser("integrate", help="integrate one grain from ejection to impact")
    _add_ejection_args(pi)
    pi.add_argument("--method", choices=["newmark", "adaptive"], default="newmark")
    pi.add_argument("--rule", choices=["linear", "log10"], default=None,
                    help="e-axis of the Table 2.2 time-step rule (newmark; default linear)")
    pi.add_argument("--dt", type=float, default=None, help="fixed time step [s] instead of the rule (newmark)")
    pi.add_argument("--rtol", type=float, default=None, help="relative tolerance (adaptive)")
    pi.add_argument("--t-max", type=float, default=20.0, help="give up after this flight time [s]")
    pi.add_argument("--path-out", metavar="FILE.nc", help="write the full path to this NetCDF file")
    _add_overwrite(pi)
    pi.set_defaults(func=_cmd_integrate)

    pb = sub.add_parser("build", help="build a trajectory database over a grid (NetCDF)")
    pb.add_argument("--grid", required=True, help="grid TOML or preset name, e.g. table21")
    pb.add_argument("--out", required=True, help="output NetCDF file, e.g. data/table21.nc")
    pb.add_argument("--method", choices=["newmark", "adaptive"], default="newmark")
    pb.add_argument("--rule", choices=["linear", "log10"], default="linear",
                    help="e-axis of the Table 2.2 time-step rule (newmark)")
    pb.add_argument("--t-max", type=float, default=None, help="give up after this flight time [s]")
    pb.add_argument("--scheduler", default=None,
                    help="threads (default), processes, synchronous, or a dask.distributed "
                         "address such as tcp://host:8786")
    pb.add_argument("--workers", type=COUNT, default=None, help="local threads/processes (default: all cores)")
    pb.add_argument("--worker-timeout", type=float, default=None, metavar="SECONDS",
                    help="tcp:// cluster: stop (finished parts kept) after this long without a worker "
                         "(default: wait, saying so)")
    pb.add_argument("--dashboard", action="store_true",
                    help="start dask's dashboard on 127.0.0.1:8787 (local clusters; off by default)")
    pb.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    pb.add_argument("--quiet", action="store_true", help="no progress bar (and no dask log lines)")
    pb.set_defaults(func=_cmd_build)

    pq = sub.add_parser("query", help="impact states from a database by interpolation (the lookup)")
    pq.add_argument("--database", required=True, help="trajectory database (NetCDF)")
    for k, h in (("e1", "ejection energy [J]"), ("theta1", "ejection angle from the vertical [degree]"),
                 ("phi1", "ejection angle from the wind [degree]"), ("d", "grain diameter [m]"),
                 ("ustar", "shear velocity [m/s]"), ("z0", "roughness length [m]")):
        pq.add_argument(f"--{k}", type=float, default=None, help=h)
    pq.add_argument("--in", dest="infile", help="CSV of points with header e1,theta1,phi1,d,ustar,z0")
    pq.add_argument("--out", help="result file for --in: .csv or .nc")
    pq.add_argument("--outside", choices=["raise", "nan", "integrate"], default="raise",
                    help="what to do outside the database grid")
    pq.add_argument("--json", action="store_true", help="print JSON (single point)")
    _add_overwrite(pq)
    pq.set_defaults(func=_cmd_query)

    pv = sub.add_parser("validate", help="measure the lookup's accuracy against direct integration")
    pv.add_argument("--database", required=True, help="trajectory database (NetCDF)")
    pv.add_argument("--n", type=COUNT, default=5000, help="random ejections (default 5000)")
    pv.add_argument("--seed", type=SEED, default=0, help="seed of the random ejections")
    pv.add_argument("--out-dir", default="figures/validation", help="where the table and figure go")
    pv.set_defaults(func=_cmd_validate)

    ps = sub.add_parser("saltation", help="Algorithm 1: the full Lagrangian saltation simulation")
    _add_run_args(ps, "table51.toml", seed_help="seed of the run (several: seed, seed+1, ...)")
    ps.add_argument("--checkpoint", help="checkpoint file (restarts from it when it exists)")
    ps.add_argument("--checkpoint-every", type=float, default=None, help="wall-clock seconds between checkpoints")
    ps.add_argument("--max-particles", type=COUNT, default=None, help="stop a runaway growth at this many grains")
    ps.set_defaults(func=_cmd_saltation)

    for name, helptext, default in (
            ("genealogy", "Algorithm 2: genealogy trees of saltating grains", "table52.toml"),
            ("des", "Algorithm 3: discrete-event simulation of the number of grains", "table53.toml")):
        pg = sub.add_parser(name, help=helptext)
        _add_run_args(pg, default, seed_help="root seed (run i uses SeedSequence(seed).spawn(seeds)[i])")
        pg.add_argument("--database", default=None, help="trajectory database of the lookup")
        pg.add_argument("--direct", action="store_true", help="integrate directly instead of the lookup")
        pg.set_defaults(func=_cmd_sampler)

    pvs = sub.add_parser("validate-sim", help="the validation path: surrogate vs direct integration in a simulation")
    pvs.add_argument("algorithm", choices=["saltation", "genealogy", "des"])
    pvs.add_argument("--config", default=None, help="setup TOML (default: the standard setup)")
    pvs.add_argument("--database", default=None, help="trajectory database of the lookup")
    pvs.add_argument("--seed", type=SEED, default=None, help="seed (saltation) or root seed (genealogy/des)")
    pvs.add_argument("--seeds", type=COUNT, default=None, help="genealogy/des: runs per trajectory model (200)")
    pvs.add_argument("--workers", type=COUNT, default=1, help="genealogy/des: processes")
    pvs.add_argument("--max-pairs", type=COUNT, default=5000, help="saltation: flights compared")
    pvs.add_argument("--out", default=None, help="output NetCDF file")
    _add_overwrite(pvs)
    pvs.add_argument("--quiet", action="store_true")
    pvs.set_defaults(func=_cmd_validate_sim)

    pc = sub.add_parser("calibrate-impact", help="fit an impact model's free parameters to measured impacts "
                                                 "and write it as an [impact] preset")
    pc.add_argument("--model", choices=["kok_renno_2009", "thesis"], default="kok_renno_2009")
    pc.add_argument("--free", default=None,
                    help="comma-separated parameters to fit (default: kok_renno_2009 alpha_r2_mean,rebound_angle; "
                         "thesis dissipation.alpha0_inf,dissipation.alpha0_sup,dissipation.v_sup,ejection.e_min)")
    pc.add_argument("--start", default=None,
                    help="TOML with the [impact] table to start from (its other values stay fixed); default: the "
                         "model's defaults on a 242 um bed")
    pc.add_argument("--sources", default=None, help="comma-separated experiments to use (default: all)")
    pc.add_argument("--quantities", default=None,
                    help="comma-separated: restitution, restitution_std, rebound_angle, n_ejecta, ejecta_speed")
    pc.add_argument("--max-angle", type=float, default=None,
                    help="use impacts at most this steep [degree from the horizontal]; saltation hits at 10-15")
    pc.add_argument("--measurements", default=None,
                    help="experiments.json (default ../shared/reference/experiments.json beside the checkout)")
    pc.add_argument("--n", type=COUNT, default=4000, help="Monte Carlo impacts per observation (thesis model)")
    pc.add_argument("--out", required=True, help="preset TOML to write")
    pc.add_argument("--report", default=None, help="Markdown report (default: beside --out, .md)")
    _add_overwrite(pc)
    pc.set_defaults(func=_cmd_calibrate_impact)

    pf = sub.add_parser("figures", help="regenerate the figures of a thesis chapter, or of the wind-feedback "
                                        "studies (feedback: steady states over u*; validation: against measurements; "
                                        "impact: impact models against measured impacts; map: Algorithm 3 over "
                                        "(alpha_sup, e_min) on a local cluster; fluxmap: Q over (u*, d) on the "
                                        "DES path with feedback, on a local cluster)")
    pf.add_argument("chapter", choices=["chapter2", "chapter4", "chapter5", "feedback", "validation", "impact", "map",
                                            "fluxmap"])
    pf.add_argument("--database", default=None,
                    help="trajectory database (chapter2: the Table 2.1 database of `make database`; chapter5: "
                         "the surrogate database of `make database`)")
    pf.add_argument("--out", default=None, help="output folder (default figures/<chapter>)")
    pf.add_argument("--format", action="append", choices=["png", "pdf"], default=None,
                    help="chapter2: image format(s), png by default")
    pf.add_argument("--seed", type=SEED, default=None, help="chapter4: seed of the Monte Carlo runs; fluxmap: seed of the runs (0)")
    pf.add_argument("--quick", action="store_true",
                    help="chapter5, feedback, validation, map, fluxmap: fewer seeds, points and shorter runs "
                         "(a quick look)")
    pf.add_argument("--measurements", default=None,
                    help="validation, impact: experiments.json (default ../shared/reference/experiments.json beside the "
                         "checkout)")
    pf.add_argument("--config", default=None,
                    help="validation: the Algorithm 1 preset (default pipelines/feedback/quartz242.toml)")
    pf.add_argument("--workers", type=COUNT, default=1,
                    help="feedback, validation: processes over runs; map, fluxmap: worker processes of their local "
                         "cluster (1: no cluster)")
    pf.add_argument("--families", default=None,
                    help="feedback, fluxmap: folder of the wind families of the DES path (kept and reused; default "
                         "OUT/families)")
    pf.add_argument("--quiet", action="store_true", help="no progress bars")
    pf.set_defaults(func=_cmd_figures)

    pw = sub.add_parser("sweep", help="run every case of a sweep file (genealogy, des or saltation) as tasks on a "
                                      "dask scheduler, gathered into one NetCDF file with a case dimension")
    pw.add_argument("--config", required=True, help="sweep TOML or preset name, e.g. sweeps/fig5_22")
    pw.add_argument("--set", action="append", metavar="KEY=VALUE", help="override every case, e.g. des.t_final=1")
    pw.add_argument("--seeds", type=COUNT, default=1, help="runs per case (default 1)")
    pw.add_argument("--seed", type=SEED, default=None,
                    help="root seed (genealogy/des: SeedSequence(seed).spawn(seeds); saltation: seed, seed+1, ...)")
    pw.add_argument("--scheduler", default="synchronous",
                    help="synchronous (default: here), threads, processes, or a dask.distributed address such as "
                         "tcp://host:8786")
    pw.add_argument("--workers", type=COUNT, default=None, help="local threads/processes (default: all cores)")
    pw.add_argument("--worker-timeout", type=float, default=None, metavar="SECONDS",
                    help="tcp:// cluster: stop (finished runs kept) after this long without a worker")
    pw.add_argument("--database", default=None, help="trajectory database of the lookup (genealogy, des)")
    pw.add_argument("--out", default=None, metavar="DIR",
                    help="folder of the gathered file DIR/<sweep name>.nc (finished runs kept for a rerun)")
    pw.add_argument("--per-run", action="store_true", help="also write each case's runs to DIR/<name>_case<i>.nc")
    _add_overwrite(pw)
    pw.add_argument("--quiet", action="store_true", help="no progress bar")
    pw.set_defaults(func=_cmd_sweep)

    pp = sub.add_parser("presets", help="list the shipped setups, grids and sweeps: names for --config and --grid")
    pp.set_defaults(func=_cmd_presets)
    return p


def main(argv=None) -> int:
    from trajdb.cluster import ClusterError

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                            format="%(levelname)s %(name)s: %(message)s")
        if not args.verbose:  # dask.distributed logs cluster start-up at INFO by default
            for name in ("distributed", "distributed.scheduler", "distributed.worker", "distributed.core",
                         "distributed.http.proxy", "distributed.nanny"):
                logging.getLogger(name).setLevel(logging.WARNING)
        args.func(args)
    except (UsageError, ValueError, OSError, MemoryError) as exc:  # bad input, and OS errors on the paths given
        print(f"trajdb: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except ClusterError as exc:  # the cluster went away: not bad input, but no traceback either
        print(f"trajdb: error: {_one_line(exc)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        print("trajdb: interrupted" + (f" ({_one_line(exc)})" if str(exc) else ""), file=sys.stderr)
        return 130
    return 0


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
