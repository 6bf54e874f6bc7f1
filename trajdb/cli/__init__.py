"""The ``trajdb`` command line: thin wrappers that parse, call the library, print.

One module per command or group of commands; this one builds the parser and runs ``main``.

Bad input prints one line ``trajdb: error: ...`` and exits with code 2,
without a traceback.  SIGINT (Ctrl-C), SIGTERM (a batch scheduler) and
SIGHUP (a closed terminal) end a command alike: one line
``trajdb: interrupted ...``, parts and checkpoints kept, exit code 128 + the
signal's number.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
import warnings

from trajdb._version import __version__
from trajdb.cli._common import (COUNT, MISSING_FOLDERS, SEED, NoResult, UsageError, _add_ejection_args,
                                _add_overwrite, _add_run_args, _one_line, _Parser, say_made_folders)
from trajdb.cli.cache import _cmd_cache
from trajdb.cli.calibrate import _cmd_calibrate_impact
from trajdb.cli.database import _cmd_build, _cmd_integrate, _cmd_query, _cmd_validate
from trajdb.cli.figures import _cmd_figures
from trajdb.cli.keys import _cmd_keys
from trajdb.cli.presets import _cmd_presets
from trajdb.cli.simulate import _cmd_sampler, _cmd_saltation, _cmd_validate_sim, _steady_text  # noqa: F401 (tests)
from trajdb.cli.sweep import _cmd_sweep

__all__ = ["main", "build_parser", "UsageError"]


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="trajdb", description="Trajectories of windblown sand grains.")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress at INFO level")
    p.add_argument("--version", action="version", version=f"trajdb {__version__}",
                   help="print the package version and exit")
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
    pi.add_argument("--turbulence", choices=["none", "langevin"], default="none",
                    help="turbulent fluctuations of the fluid velocity seen (langevin: newmark only)")
    pi.add_argument("--seed", type=int, default=0, help="seed of the langevin draws (default 0)")
    _add_overwrite(pi)
    pi.set_defaults(func=_cmd_integrate)

    pb = sub.add_parser("build", help="build a trajectory database over a grid (NetCDF; a grid with "
                                      "[stochastic]: a stochastic database)")
    pb.add_argument("--grid", required=True, help="grid TOML or preset name, e.g. table21")
    pb.add_argument("--out", required=True, help="output NetCDF file, e.g. data/table21.nc")
    pb.add_argument("--set", action="append", metavar="physics.KEY=VALUE",
                    help="override the grid's [physics], e.g. --set physics.rho_air=0.015 (repeatable)")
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
    pv.add_argument("--n", type=COUNT, default=None,
                    help="random ejections (default 5000; a stochastic database: 500)")
    pv.add_argument("--realisations", type=COUNT, default=1000,
                    help="a stochastic database: draws and direct flights per ejection (default 1000)")
    pv.add_argument("--workers", type=COUNT, default=1,
                    help="a stochastic database: processes for the direct flights (default 1)")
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
            ("des", "Algorithm 3: discrete-event simulation of the number of grains (an Algorithm 1 feedback "
                    "preset as --config: with wind feedback)", "table53.toml")):
        pg = sub.add_parser(name, help=helptext)
        _add_run_args(pg, default, seed_help="root seed (run i uses SeedSequence(seed).spawn(seeds)[i])")
        pg.add_argument("--database", default=None, help="trajectory database of the lookup")
        pg.add_argument("--direct", action="store_true", help="integrate directly instead of the lookup")
        if name == "des":
            pg.add_argument("--family-cache", default=None, metavar="DIR",
                            help="with an Algorithm 1 feedback preset as --config (e.g. feedback/quartz242): the "
                                 "DES with wind feedback runs on a wind family whose shape it iterates to "
                                 "self-consistency, kept in DIR and reused when its inputs match (default "
                                 "$TRAJDB_CACHE_DIR/families, else ~/.cache/trajdb/families)")
            pg.add_argument("--shape-iterations", type=COUNT, default=None, metavar="N",
                            help="with an Algorithm 1 feedback preset: at most N iterations of the family's shape "
                                 "(default 10; the last one is always on the full family)")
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
    pc.add_argument("--angle-law", choices=["none", "linear"], default=None,
                    help="kok_renno_2009: the rebound's dependence on the impact angle (linear: e = e_a - e_b "
                         "sin theta_i and a linear mean rebound angle; default free then e_a,e_b,rebound_angle_0,"
                         "rebound_angle_slope); default: the --start table's, else none")
    pc.add_argument("--sources", default=None, help="comma-separated experiments to use (default: all)")
    pc.add_argument("--quantities", default=None,
                    help="comma-separated: restitution, restitution_std, rebound_angle, n_ejecta, ejecta_speed")
    pc.add_argument("--max-angle", type=float, default=None,
                    help="use impacts at most this steep [degree from the horizontal]; saltation hits at 10-15")
    pc.add_argument("--measurements", default=None,
                    help="measurements file (default: the one shipped with trajdb, trajdb/data/measurements.json; "
                         "a file in experiments.json's layout is read too)")
    pc.add_argument("--n", type=COUNT, default=4000, help="Monte Carlo impacts per observation (thesis model)")
    pc.add_argument("--out", required=True, help="preset TOML to write")
    pc.add_argument("--report", default=None, help="Markdown report (default: beside --out, .md)")
    _add_overwrite(pc)
    pc.set_defaults(func=_cmd_calibrate_impact)

    pf = sub.add_parser("figures", help="regenerate the figures of a thesis chapter, or of the wind-feedback "
                                        "studies (feedback: steady states over u*; validation: against measurements; "
                                        "impact: impact models against measured impacts; map: Algorithm 3 over "
                                        "(alpha_sup, e_min) on a local cluster; fluxmap: Q over (u*, d) on the "
                                        "DES path with feedback, on a local cluster; thresholds: the impact "
                                        "threshold against the fluid and measured thresholds; planets: fluid and "
                                        "impact thresholds per planet preset, cached in the output folder)")
    pf.add_argument("chapter", choices=["chapter2", "chapter4", "chapter5", "feedback", "validation", "impact", "map",
                                            "fluxmap", "thresholds", "planets"])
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
                    help="validation, impact, thresholds: measurements file (default: the one shipped with trajdb, "
                         "trajdb/data/measurements.json; a file in experiments.json's layout is read too)")
    pf.add_argument("--config", default=None,
                    help="validation: the Algorithm 1 preset (default pipelines/feedback/quartz242.toml); "
                         "thresholds: the preset (default pipelines/calibrated/creyssels242.toml)")
    pf.add_argument("--workers", type=COUNT, default=1,
                    help="feedback, validation: processes over runs; thresholds: over diameters; map, fluxmap: worker "
                         "processes of their local cluster (1: no cluster)")
    pf.add_argument("--families", default=None,
                    help="feedback, fluxmap: folder of the wind families of the DES path (kept and reused; default "
                         "OUT/families)")
    pf.add_argument("--family-shape", choices=["alg1", "des"], default="alg1",
                    help="fluxmap: the wind families' stress shape from Algorithm 1 runs at reference u* (alg1, "
                         "default) or iterated to self-consistency on each cell's DES (des: Algorithm 1 only at "
                         "the held-out checks)")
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

    pk = sub.add_parser("keys", help="every key of a setup, grid or sweep: units, range, default, meaning")
    pk.add_argument("config", nargs="?", default=None,
                    help="saltation, genealogy, des, sweep or grid (the schema), or a preset name or file (its "
                         "values beside the defaults); none: the list of schemas")
    pk.set_defaults(func=_cmd_keys)

    pcache = sub.add_parser("cache", help="the lookup's tables on disk: list them (info) or remove them (clear)")
    pcache.add_argument("action", choices=["info", "clear"])
    pcache.add_argument("which", nargs="?", default=None,
                        help="clear: only this database's table (a database file, or a key from `cache info`)")
    pcache.set_defaults(func=_cmd_cache)
    return p


def _interrupt(signum, frame):
    """The command line's handler of SIGINT, SIGTERM and SIGHUP: the same ``KeyboardInterrupt`` for each."""
    raise KeyboardInterrupt


def _redelivering(hook):
    """``sys.unraisablehook`` that delivers again a signal's ``KeyboardInterrupt`` raised where Python can only
    print and drop it (a weakref or import-lock callback during start-up), so that it is raised in ordinary code
    instead of being lost; anything else goes to ``hook``."""
    def unraisable(args):
        if args.exc_type is KeyboardInterrupt:
            import signal

            from trajdb.signals import last_signal

            signal.raise_signal(last_signal() or signal.SIGINT)
            return
        hook(args)

    return unraisable


def main(argv=None) -> int:
    """Run the ``trajdb`` command; returns its exit code.

    0: done; 2: bad input (one line); 1: the cluster went away, or nothing valid came out (``integrate``: the
    grain did not land), one line;
    128 + N: ended by signal N (SIGINT 130, SIGTERM 143, SIGHUP 129), with
    parts and checkpoints kept for a rerun.
    """
    from trajdb.signals import handling, reset_last_signal

    reset_last_signal()
    hook = sys.unraisablehook
    sys.unraisablehook = _redelivering(hook)
    try:
        with handling(_interrupt):
            return _main(argv)
    finally:
        sys.unraisablehook = hook


@contextlib.contextmanager
def _one_line_warnings():
    """A setup's :class:`~trajdb.scaling.GrainUnitsWarning` as one line on stderr, every time."""
    from trajdb.scaling import GrainUnitsWarning

    with warnings.catch_warnings():
        warnings.simplefilter("always", GrainUnitsWarning)
        show = warnings.showwarning
        warnings.showwarning = lambda msg, cat, *a, **k: (
            print(f"trajdb: warning: {msg}", file=sys.stderr) if issubclass(cat, GrainUnitsWarning)
            else show(msg, cat, *a, **k))
        yield


def _main(argv) -> int:
    from trajdb.cluster import ClusterError
    from trajdb.signals import last_signal, signal_name

    parser = build_parser()
    MISSING_FOLDERS.clear()
    try:
        args = parser.parse_args(argv)
        logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                            format="%(levelname)s %(name)s: %(message)s")
        if not args.verbose:  # dask.distributed logs cluster start-up at INFO by default
            for name in ("distributed", "distributed.scheduler", "distributed.worker", "distributed.core",
                         "distributed.http.proxy", "distributed.nanny"):
                logging.getLogger(name).setLevel(logging.WARNING)
        with _one_line_warnings():
            args.func(args)
        say_made_folders()  # on success only: an error stays one line
    except (UsageError, ValueError, OSError, MemoryError) as exc:  # bad input, and OS errors on the paths given
        print(f"trajdb: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except NoResult as exc:  # good input, nothing valid out (a grain that did not land)
        print(f"trajdb: error: {_one_line(exc)}", file=sys.stderr)
        return 1
    except ClusterError as exc:  # the cluster went away: not bad input, but no traceback either
        print(f"trajdb: error: {_one_line(exc)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        import signal

        signum = last_signal() or signal.SIGINT
        by = "" if signum == signal.SIGINT else f" by {signal_name(signum)}"
        print(f"trajdb: interrupted{by}" + (f" ({_one_line(exc)})" if str(exc) else ""), file=sys.stderr)
        return 128 + signum
    return 0
