"""nhcodegen command line: models, generate, verify, show, simulate, sweep.

Only parses arguments and calls the public API of ``codegen``. Exit codes: 0 ok, 1 a
property check failed (or a simulation diverged), 2 bad input or usage; every error is one
line on stderr (``--debug`` shows the traceback).

Three ways in, one parser: the console script ``nhcodegen``, ``python -m codegen`` and, in a
source checkout, ``python cli.py`` (a shim over :func:`main`).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from pathlib import Path
from typing import Any


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line (argparse prints the usage first), exit code 2."""

    def error(self, message: str):
        self.exit(2, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


def _progress(quiet: bool):
    t0 = time.perf_counter()

    def say(msg: str) -> None:
        if not quiet:
            print(f"[{time.perf_counter() - t0:6.2f} s] {msg}", file=sys.stderr, flush=True)

    return say


def cmd_models(args: argparse.Namespace) -> int:
    from codegen.tools.report import models_json, models_table

    print(json.dumps(models_json(), indent=2) if args.json else models_table())
    return 0


def _time_limit(args: argparse.Namespace):
    """``--time-limit`` for the derivations that run inside other API calls (generate,
    ensure_package)."""
    from codegen.model.derive import default_time_limit

    if args.time_limit is None:
        return contextlib.nullcontext()
    return default_time_limit(args.time_limit)


def cmd_generate(args: argparse.Namespace) -> int:
    from codegen.pipeline import BuildOptions, DeriveOptions, GenerateConfig, generate

    with _time_limit(args):
        g = generate(args.spec, GenerateConfig(
            out=Path(args.out), derive=DeriveOptions(chained=args.chained),
            build=BuildOptions(compile=not args.no_compile, fmu=args.fmu)),
                     progress=_progress(args.quiet))
    stages = ", ".join(f"{k} {v:.2f} s" for k, v in g.timings.items())
    print(f"wrote {g.path} ({'compiled' if g.compiled else 'not compiled'}; {stages})")
    if args.fmu:
        for kind in ("controller", "plant"):
            print(f"wrote {g.path / f'{g.path.name}_{kind}.fmu'} (FMI 2.0 co-simulation)")
    return 0


def cmd_verify(args: argparse.Namespace) -> int:
    from codegen.errors import PropertyError
    from codegen.model.derive import check_rows, report_table
    from codegen.verification import verify

    try:
        d = verify(args.spec, chained=args.chained, progress=_progress(args.quiet),
                   time_limit=args.time_limit)
    except PropertyError as exc:
        if args.json:  # the rows so far and the error; the error line follows on stderr
            print(json.dumps({"model": exc.model, "ok": False,
                              "checks": check_rows(exc.checks), "error": str(exc)},
                             indent=2))
        elif exc.checks:  # the table so far, the failed row last; the error line follows
            print(report_table(exc.checks))
        raise
    print(json.dumps(d.to_json(), indent=2) if args.json else d.report())
    for c in d.checks:  # what passed but needs acting on, once more where it is seen
        if c.warning:
            print(f"warning: {d.spec.name}: {c.name}: {c.warning}", file=sys.stderr)
    return 0 if d.ok else 1


def cmd_show(args: argparse.Namespace) -> int:
    import codegen
    from codegen.tools.report import show

    if args.geometry:
        from codegen.tools.report import show_geometry

        print(show_geometry(codegen.load_model(args.spec)))
        return 0
    d = codegen.derive(args.spec, chained=args.chained, progress=_progress(args.quiet),
                       time_limit=args.time_limit)
    what = [w.strip() for w in args.what.split(",")] if args.what else None
    print(show(d, what=what, latex=args.latex, chained_coords=args.z))
    return 0


def _parse_p(items: list[str]) -> dict:
    from codegen.errors import SpecError

    out = {}
    for it in items or []:
        if "=" not in it:
            raise SpecError("--p", it, "expected NAME=VALUE")
        k, v = it.split("=", 1)
        try:
            out[k.strip()] = float(v)
        except ValueError:
            raise SpecError("--p", k, f"{v!r} is not a number") from None
    return out


#: the largest |value| of a ``--goal`` entry: the closed loop counts a state beyond 1e8 as
#: diverged, and the start's chained coordinates relative to a farther goal overflow
GOAL_MAX = 1e6


def _parse_goal(text: str | None) -> dict | None:
    """``x=2,y=-1,theta=0.5`` → {"x": 2.0, "y": -1.0, "theta": 0.5} (keys checked later):
    each key once, each value finite with |value| <= GOAL_MAX."""
    from codegen.errors import SpecError

    if text is None:
        return None
    out = {}
    for it in text.split(","):
        k, eq, v = it.partition("=")
        if not eq or not k.strip():
            raise SpecError("--goal", it, "expected NAME=VALUE[,NAME=VALUE...], e.g. "
                            "x=2,y=-1,theta=0.5")
        key = k.strip()
        try:
            val = float(v)
        except ValueError:
            raise SpecError("--goal", key, f"{v!r} is not a number") from None
        if val != val or val in (float("inf"), float("-inf")):
            raise SpecError("--goal", key, f"{v!r} is not a finite number")
        if abs(val) > GOAL_MAX:
            raise SpecError("--goal", key, f"{v!r} is too far: at most {GOAL_MAX:g} in "
                            "magnitude")
        if key in out:
            raise SpecError("--goal", key, "given twice")
        out[key] = val
    return out


def _check_goal(goal: dict | None, pkg: object) -> None:
    from codegen.errors import SpecError

    if goal is None:
        return
    spec = pkg.metadata.get("goal")  # type: ignore[attr-defined]
    name = pkg.metadata["name"]  # type: ignore[attr-defined]
    if spec is None:
        raise SpecError("--goal", name, "the spec declares no planar symmetry "
                        "([coordinates] position and headings): no goal poses")
    for k in goal:
        if k not in spec["keys"]:
            raise SpecError("--goal", k, f"not a goal key of {name}; keys: "
                            f"{', '.join(spec['keys'])}")


#: ``simulate --plot``: the figure formats and the resolution (dots per inch) by default
FIGURE_FORMATS = ("png", "pdf", "svg")
FIGURE_DPI = 110
#: the accepted ``--dpi`` range
DPI_RANGE = (20, 1200)


def _check_figure_options(args: argparse.Namespace) -> None:
    """``--format`` and ``--dpi`` go with ``--plot``; the dpi within :data:`DPI_RANGE`."""
    from codegen.errors import ArgumentError

    for flag, val in (("format", args.format), ("dpi", args.dpi)):
        if val is not None and not args.plot:
            raise ArgumentError(flag, "applies to the figures: give --plot DIR too")
    if args.dpi is not None and not DPI_RANGE[0] <= args.dpi <= DPI_RANGE[1]:
        raise ArgumentError("dpi", f"must be an integer from {DPI_RANGE[0]} to "
                            f"{DPI_RANGE[1]}, got {args.dpi}")


def cmd_simulate(args: argparse.Namespace) -> int:
    import numpy as np

    from codegen.errors import ArgumentError, SpecError
    from codegen.tools import references as refs
    from codegen.tools.simulate import ensure_package, import_package, save_result, summary
    from codegen.tools.sweep import check_horizon, check_output, check_plot_dir

    check_horizon(args.T, args.dt)  # what is given; the spec's defaults are checked later
    if args.seed is not None and args.seed < 0:
        raise ArgumentError("seed", f"must be a non-negative integer, got {args.seed}")
    if args.out:
        check_output(args.out, (".npz", ".csv"))
    if args.plot:
        check_plot_dir(args.plot)
    _check_figure_options(args)
    pv = _parse_p(args.p)
    goal = _parse_goal(args.goal)
    track, q0 = refs.parse_track(args.track), refs.parse_q0(args.q0)
    refs.check_combination(goal, args.plan, track)
    say = _progress(args.quiet)
    with _time_limit(args):
        pkg_dir = ensure_package(args.target, out=args.gen_dir, progress=say)
    pkg = import_package(pkg_dir)
    for k in pv:
        if k not in pkg.P_NAMES:
            raise SpecError("--p", k, f"unknown parameter; known: {', '.join(pkg.P_NAMES)}")
    _check_goal(goal, pkg)
    if goal is not None:  # the goal is a set of entries of p
        pv.update(pkg.goal_params(goal))
    dist = None if args.no_disturbance else "paper"
    run: dict = dict(T=args.T, dt=args.dt, seed=args.seed, disturbance=dist,
                     sampled=args.sampled)
    if q0 is not None:
        run["q0"] = refs.q0_vector(q0, pkg)
    if args.plan:  # issue 26: follow a plan to the goal, or a reference
        run.update(goal=goal, plan=True)
    elif track is not None:
        run["reference"] = refs.make_reference(track, pkg)
    say(f"simulating {pkg.metadata['name']} ({'compiled' if pkg.compiled else 'serialized'})")
    try:
        res = pkg.simulate(p=pv or None, **run)
    except pkg.SimulationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    res = dict(res)
    res["theta_base"] = np.asarray(pkg.functions["theta_base"](res["theta"], res["p"])).ravel()
    print(summary(res, pkg.metadata))
    if goal is not None:
        target = pkg.goal_q(p=pv)
        err = res["q"][-1] - target
        print(f"goal {args.goal}: target q = {np.round(target, 6).tolist()}, final "
              f"|q - target| = {np.linalg.norm(err):.4g}")
    if args.plan or track is not None:
        print(refs.tracking_summary(res, pkg, goal if args.plan else None))
    if args.out:
        saved = save_result(res, args.out, pkg.metadata, seed=args.seed, dt=args.dt,
                            disturbance=dist, goal=goal)
        print(f"wrote {saved}")
    if args.plot:
        _plot(args, pkg, res, run, pv, goal is not None, say)
    return 0


def _plot(args: argparse.Namespace, pkg: Any, res: dict, run: dict, pv: dict, goal: bool,
          say: Any) -> None:
    """``simulate --plot``: the ablation runs (the same run with adaptation off, without
    the sliding term) and the figures, the goal's target q drawn in a goal run."""
    from codegen.tools.figures import write_figures

    ablation = None
    if not args.no_ablation:
        say("ablation runs")
        ablation = {"paper law": res}
        ablation["adaptation off"] = pkg.simulate(p={**pv, "adapt_scale": 0.0}, **run)
        ablation["no sliding term"] = pkg.simulate(p={**pv, "sliding_scale": 0.0}, **run)
    files = write_figures(res, pkg.metadata, args.plot, ablation=ablation,
                          disturbance=run["disturbance"] is not None,
                          target=pkg.goal_q(p=pv) if goal else None,
                          fmt=args.format or "png", dpi=args.dpi or FIGURE_DPI)
    print(f"wrote {len(files)} figures to {args.plot}: " + ", ".join(f.name for f in files))


def cmd_sweep(args: argparse.Namespace) -> int:
    from codegen.tools.simulate import ensure_package
    from codegen.tools.sweep import SweepInterrupted, check_arguments, check_output, sweep

    check_arguments(args.runs, T=args.T, dt=args.dt, seed=args.seed, workers=args.workers)
    if args.scheduler is not None:  # the address and dask.distributed, before any work
        from codegen.tools.distributed import check_scheduler

        check_scheduler(args.scheduler)
    if args.out:
        check_output(args.out)
    pv = _parse_p(args.p)  # NAME=VALUE here, the names once the package is known
    with _time_limit(args):
        pkg_dir = ensure_package(args.target, out=args.gen_dir,
                                 progress=_progress(args.quiet))
    kw = {"T": args.T, "dt": args.dt, "seed": args.seed, "engine": args.engine,
          "p": pv or None, "progress": not args.quiet}
    try:
        if args.scheduler is not None:
            from codegen.errors import ArgumentError
            from codegen.tools.distributed import cluster_executor

            try:
                with cluster_executor(args.scheduler) as (executor, nthreads):
                    res = sweep(pkg_dir, args.runs, workers=args.workers or nthreads,
                                executor=executor, **kw)
            except ArgumentError as exc:  # a malformed answer: the executor is the cluster
                if exc.name != "executor":
                    raise
                raise ArgumentError("scheduler", exc.problem) from None
        else:
            res = sweep(pkg_dir, args.runs, workers=args.workers, **kw)
    except SweepInterrupted as exc:  # Ctrl-C: the finished runs, then exit 130
        part = exc.result
        wrote = f"; wrote {part.save(args.out)}" if args.out else ""
        print(f"interrupted: {len(part.diverged)} of {args.runs} runs finished{wrote}",
              file=sys.stderr)
        return 130
    print(res.summary())
    if args.out:
        print(f"wrote {res.save(args.out)}")
    return 1 if res.diverged.any() else 0


def _seconds(text: str) -> float:
    """``--time-limit``: a number of seconds in (0, MAX_TIME_LIMIT] (argparse names the
    flag in its one-line error)."""
    from codegen.model.derive import MAX_TIME_LIMIT

    try:
        val = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not 0 < val <= MAX_TIME_LIMIT:  # NaN fails too
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, at most "
                                         f"{MAX_TIME_LIMIT:g}, got {text!r}")
    return val


def _add_time_limit(p: argparse.ArgumentParser) -> None:
    from codegen.model.derive import MAX_TIME_LIMIT

    p.add_argument("--time-limit", type=_seconds, default=None, metavar="SECONDS",
                   help="time budget of the derivation (default 600 s, at most "
                   f"{MAX_TIME_LIMIT:g} s); past it the stage that was running is named and "
                   "nothing is written")
    p.add_argument("--memory-limit", default="4GiB", metavar="SIZE",
                   help="memory the derivation may take (default 4GiB; e.g. 300MiB, 8G; "
                   "'none': no limit): it runs in a child process under RLIMIT_AS, and "
                   "past the limit the stage is named and nothing is written")


def _memory_limit(args: argparse.Namespace):
    """``--memory-limit`` for every derivation of the verb (in a child process)."""
    from codegen.isolate import memory_limit, parse_size

    if getattr(args, "memory_limit", None) is None:
        return contextlib.nullcontext()
    return memory_limit(parse_size(args.memory_limit))


def _add_common(p: argparse.ArgumentParser,
                spec_help: str = "bundled model name or path to a spec .toml") -> None:
    p.add_argument("spec", metavar="SPEC|NAME", help=spec_help)
    p.add_argument("--chained", choices=("spec", "auto"), default="spec",
                   help="chained transform from the spec (default) or automatic search")
    p.add_argument("--quiet", action="store_true", help="no progress messages")
    _add_time_limit(p)


def _add_model_verbs(sub) -> None:
    """models, generate, verify, show: the verbs on a spec."""
    p = sub.add_parser("models", help="list the bundled models")
    p.add_argument("--json", action="store_true",
                   help="print a JSON document: models and families")
    p.set_defaults(fn=cmd_models)

    p = sub.add_parser("generate", help="generate the controller package")
    _add_common(p)
    p.add_argument("--out", default="generated", help="output directory (default generated/)")
    p.add_argument("--no-compile", action="store_true",
                   help="skip the C compiler (serialized CasADi functions only)")
    p.add_argument("--fmu", action="store_true",
                   help="also write NAME/NAME_controller.fmu and NAME/NAME_plant.fmu: the "
                        "controller and the plant as FMI 2.0 co-simulation FMUs (needs a C "
                        "compiler)")
    p.set_defaults(fn=cmd_generate)

    p = sub.add_parser("verify", help="run every property check and print the table")
    _add_common(p)
    p.add_argument("--json", action="store_true",
                   help="print a JSON document: model, ok and the checks as rows with name, "
                        "ok, how, detail")
    p.set_defaults(fn=cmd_verify)

    p = sub.add_parser("show", help="print S, T1, T2, Psi, Z, M3, C3, G3, B3, Phi, u_d, tau")
    _add_common(p)
    p.add_argument("--latex", action="store_true", help="LaTeX instead of pretty-printing")
    p.add_argument("--what", help="comma-separated subset, e.g. M3,C3,Phi")
    p.add_argument("--z", action="store_true",
                   help="dynamics in chained coordinates Z, u (when T1 inverts in closed form)")
    p.add_argument("--geometry", action="store_true",
                   help="Lie brackets, distributions, involutivity, transform found")
    p.set_defaults(fn=cmd_show)


def _add_run_verbs(sub) -> None:
    """simulate, sweep: the verbs on a package (generated first if needed)."""
    from codegen.tools.simulate import TARGET_RULES

    target_help = "bundled model name, spec .toml or generated package directory (below)"
    p = sub.add_parser("simulate", help="closed-loop simulation (generates first if needed)",
                       epilog=TARGET_RULES)
    p.add_argument("target", metavar="NAME|SPEC|DIR", help=target_help)
    p.add_argument("--T", type=float, default=None, help="horizon in s (spec default)")
    p.add_argument("--dt", type=float, default=None, help="RK4 step in s (spec default)")
    p.add_argument("--seed", type=int, default=None, help="disturbance seed")
    p.add_argument("--no-disturbance", action="store_true")
    p.add_argument("--sampled", action="store_true", help="hold tau over each step")
    p.add_argument("--p", action="append", metavar="NAME=VALUE",
                   help="override a runtime parameter (repeat the flag for more)")
    p.add_argument("--goal", metavar="x=X,y=Y,theta=A",
                   help="drive to this goal pose (specs with planar symmetry; keys are the "
                        "spec's position and first heading)")
    p.add_argument("--plan", action="store_true",
                   help="plan a motion to --goal (within the domain and [limits]) and "
                        "follow it; T default: the plan's duration + 10 s")
    p.add_argument("--track", metavar="circle:r=R,v=V|figure8:a=A,v=V|FILE.csv",
                   help="track a reference: a built-in one or a CSV (columns t and the "
                        "coordinates); T default: its duration")
    p.add_argument("--q0", metavar="x=X,y=Y,...",
                   help="start pose by coordinate name (a coordinate not named is 0)")
    p.add_argument("--plot", metavar="DIR", help="write the figures to DIR")
    p.add_argument("--format", choices=FIGURE_FORMATS, default=None,
                   help="figure format for --plot (default png)")
    p.add_argument("--dpi", type=int, default=None,
                   help=f"figure resolution for --plot (default {FIGURE_DPI})")
    p.add_argument("--no-ablation", action="store_true", help="skip the ablation figure")
    p.add_argument("--out", metavar="FILE", help="save the run as .npz or .csv (with a plan "
                   "or a reference also q_ref.NAME and the tracking errors)")
    p.add_argument("--gen-dir", default="generated", help="where packages are generated")
    p.add_argument("--quiet", action="store_true")
    _add_time_limit(p)
    p.set_defaults(fn=cmd_simulate)

    p = sub.add_parser("sweep", help="Monte Carlo: disturbed runs with random initial states "
                       "and parameter errors, on all cores", epilog=TARGET_RULES)
    p.add_argument("target", metavar="NAME|SPEC|DIR", help=target_help)
    p.add_argument("--runs", type=int, default=1000)
    p.add_argument("--T", type=float, default=None, help="horizon in s (spec default)")
    p.add_argument("--dt", type=float, default=None, help="RK4 step in s (spec default)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--p", action="append", metavar="NAME=VALUE",
                   help="override a runtime parameter of every run (repeat the flag for more)")
    p.add_argument("--workers", type=int, default=None, help="threads (default: all cores)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT|local[:N]",
                   help="run on a Dask cluster (pip install '.[dask]'); every worker must "
                        "see the package directory at the same path; local or local:N "
                        "starts a LocalCluster of N worker processes (default: one per "
                        "core)")
    p.add_argument("--engine", choices=("map", "batched"), default="map",
                   help="map: the loop in q per run; batched: the runs as SIMD lanes of the "
                        "loop in chained coordinates (where the model has one)")
    p.add_argument("--out", metavar="FILE.json",
                   help="write the settings and every run (seed, q0, theta, outcome, "
                        "theta_hat at T); Ctrl-C writes the finished runs")
    p.add_argument("--gen-dir", default="generated")
    p.add_argument("--quiet", action="store_true", help="no progress bar or messages")
    _add_time_limit(p)
    p.set_defaults(fn=cmd_sweep)


def build_parser() -> argparse.ArgumentParser:
    """The ``nhcodegen`` argument parser: one sub-parser per verb.

    Returns
    -------
    argparse.ArgumentParser
        Its ``parse_args`` sets ``fn``, the ``cmd_*`` function of the verb.
    """
    from codegen import __version__

    ap = _Parser(
        prog="nhcodegen",
        description="Generate verified adaptive robust controllers for nonholonomic robots.")
    ap.add_argument("--version", action="version", version=f"nhcodegen {__version__}")
    ap.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = ap.add_subparsers(dest="verb", required=True, metavar="VERB")
    _add_model_verbs(sub)
    _add_run_verbs(sub)
    for verb in sub.choices.values():  # --debug after the verb too
        verb.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                          help="show tracebacks")
    return ap


def _input(args: argparse.Namespace) -> str:
    """What the verb works on, for an error that does not say (SPEC, TARGET or the verb)."""
    return getattr(args, "spec", None) or getattr(args, "target", None) or args.verb


def main(argv: list[str] | None = None) -> int:
    """Run one ``nhcodegen`` verb.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after the program name (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit code: 0 ok, 1 a check failed or a run diverged, 2 bad input, 130
        interrupted. ``--help``, ``--version`` and usage errors exit through
        :class:`SystemExit` as argparse does (0, 0 and 2).
    """
    try:
        from codegen.errors import ArgumentError, CodegenError, one_line
        ap = build_parser()
    except ImportError as exc:  # pragma: no cover
        print(f"nhcodegen: cannot import codegen: {exc}", file=sys.stderr)
        return 2
    args = ap.parse_args(argv)
    try:
        with _memory_limit(args):
            return int(args.fn(args) or 0)
    except ArgumentError as exc:
        if args.debug:
            raise
        print(f"error: {exc.flag}: {exc.problem}", file=sys.stderr)
        return exc.exit_code
    except CodegenError as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except (RecursionError, MemoryError, OverflowError) as exc:
        # sympy, tomllib or numpy giving up on an input too large or nested too deeply
        if args.debug:
            raise
        why = ("the input is nested too deeply" if isinstance(exc, RecursionError) else
               "the input is too large" if isinstance(exc, MemoryError) else
               "a number in the input is too large")
        print(f"error: {_input(args)}: {type(exc).__name__}: {one_line(exc)} ({why})",
              file=sys.stderr)
        return 2
    except OSError as exc:  # a file that cannot be read or written
        if args.debug:
            raise
        print(f"error: {exc.filename or _input(args)}: {exc.strerror or one_line(exc)}",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
