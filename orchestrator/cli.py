"""unicycle-cosim: design, build, run and check the robust unicycle controller and its FMUs.

Exit status of ``design``, ``build`` and ``run``:

0  ok (for ``run``: every constraint held, or --allow-violations);
1  a failure: an FMU, solver, numpy or control-law error, or a design whose a-posteriori LMI check failed (the
   message names each failing inequality and its margin; --allow-unverified uses the design anyway and records
   it in the design JSON);
2  the user's input: a bad argument, a bad scenario, a scenario the variant cannot be designed for, or a refused
   output path (``orchestrator.api.USER_ERRORS``); checked before any design or simulation starts;
3  ``run`` only: a constraint was violated (the results are still written);
130, 143  stopped by SIGINT (Ctrl-C) or SIGTERM: the work stops at its next safe point (between two designs or
   FMU builds, before a simulation step, between two result files), the FMUs are terminated and freed, the
   temporary and staging folders removed, the previous outputs left as they were, and one line says where
   ("interrupted at t = 1.234 s of 40 s (SIGINT)").

``sweep`` (a robustness campaign on Dask, ``orchestrator.sweep``) exits 0 when every case kept its constraints, 3
when a case violated one, 1 when a case errored (before 3), 2 for a bad campaign file or option, 130/143 when
stopped (the finished cases stay in the campaign folder; ``--resume`` continues).  ``check`` exits 0 when every
FMU passed, 1 when one or more have problems (their number on stderr), 2 for a bad argument or a JUnit file that
may not be written (refused before any check), 125 when the checks ran but the file system refused to write the
JUnit file (a full disk), 130/143 when stopped (``orchestrator.check``).  A write the file system refuses (a full
disk) is exit 1 for the other commands, one line naming the output and the file.  Errors are one line on stderr.
Progress goes to stderr (none with ``--quiet``): the FMU build as one step ("building the FMUs into D/ ... done in
7.9 s"), then a bar with the simulated time, its rate (simulated seconds per wall-clock second) and the time left.

Start-up: this module imports only the standard library; ``main`` installs the signal handlers before anything
else, then the parser imports numpy (and nothing heavy), and each sub-command imports what it needs (cvxpy, casadi,
scipy, matplotlib, fmpy, distributed) once the arguments are parsed, so ``--help`` and argument errors are fast and
a Ctrl-C during any of these imports is honoured like one during the work.

Outputs (``run --out``, default ``results/<scenario>-<variant>``; ``build --out-dir`` and the FMUs ``run
--fmu-dir`` rebuilds; ``design --out``) are written through ``fmu_src.outputs.Staged``: staged beside the target and
swapped in complete; an existing folder is replaced only if this tool wrote it (marker file ``.unicycle-cosim``) or
it is empty, an existing file only if it is a design JSON this tool wrote (or with ``design --force``).
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import textwrap
import threading
import time
import warnings
from pathlib import Path

from fmu_src.outputs import MARKER, Interrupted, OutputError, Staged, Stop, WriteError, check_apart, owns_folder

from . import ENGINES, FMU_KINDS, MASTERS
from .check import EXIT_PROBLEMS, EXIT_REPORT_UNWRITTEN

EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_VIOLATION = 0, 1, 2, 3
#: the signals that stop a command cleanly; its exit status is then 128 + the signal number (130, 143)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
BAR_FORMAT = ("{desc}: {percentage:3.0f}%|{bar}| t = {n:.1f}/{total:g} s [{elapsed}<{remaining}, "
              "{rate_noinv_fmt}]")


@contextlib.contextmanager
def _stop_on_signals():
    """A ``Stop`` that SIGINT and SIGTERM request while the block runs (the previous handlers are restored after).

    The handler only records the request: the work stops at its next check, never from inside an FMU call or a
    ctypes callback.  Outside the main thread, where Python cannot install handlers, the signals keep theirs.
    """
    stop = Stop()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {sig: signal.signal(sig, lambda signum, frame: stop.request(signum)) for sig in STOP_SIGNALS}
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextlib.contextmanager
def _step(quiet: bool, text: str):
    """Show ``text`` as one step on stderr: "<text> ... done in 7.9 s" (or "failed", "stopped")."""
    if quiet:
        yield
        return
    print(f"{text} ... ", end="", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    try:
        yield
    except Interrupted:
        print("stopped", file=sys.stderr)
        raise
    except BaseException:
        print("failed", file=sys.stderr)
        raise
    print(f"done in {time.perf_counter() - t0:.1f} s", file=sys.stderr)


@contextlib.contextmanager
def _simulation_bar(quiet: bool, desc: str):
    """A ``progress(t, stop_time)`` callback drawing, from its first call on (when the simulation starts), a bar of
    the simulated time, its rate (simulated seconds per wall-clock second) and the time left on stderr; None with
    ``quiet``."""
    if quiet:
        yield None
        return
    from tqdm import tqdm

    bars = []

    def progress(t: float, stop_time: float) -> None:
        if not bars:
            bars.append(tqdm(total=stop_time, desc=desc, unit="s", leave=False, file=sys.stderr,
                             bar_format=BAR_FORMAT))
        bars[0].update(t - bars[0].n)

    try:
        yield progress
    finally:
        for bar in bars:
            bar.close()


#: the exit status lines of ``design``, ``build`` and ``run`` in their ``--help``
_EXIT_STATUS = """exit status:
  0      ok{ok}
  1      a failure: an FMU, solver or law error, a design whose LMI check failed (see --allow-unverified), a
         write the file system refused (a full disk; the line names the file){one}
  2      the user's input: a bad argument, scenario or output path (refused before any work, in one line)
{three}  130    stopped by SIGINT (Ctrl-C), 143 by SIGTERM: the previous outputs are left as they were"""


def _wrap(text: str) -> str:
    """A sub-command's description, wrapped (its ``--help`` keeps the layout of the exit statuses as written)."""
    return textwrap.fill(text, 110)


def _epilog(status: str, examples: list[str]) -> str:
    """The end of a sub-command's ``--help``: its exit statuses and examples."""
    return status + "\n\nexamples:\n" + "\n".join(f"  unicycle-cosim {e}" for e in examples)


def _add_common(p: argparse.ArgumentParser, scenarios: list[str], variants, default_variant: str,
                solvers) -> None:
    p.add_argument("--scenario", default="paper",
                   help=f"a preset ({', '.join(scenarios)}) or a scenario TOML file (default: %(default)s)")
    p.add_argument("--variant", default=default_variant, choices=variants,
                   help="controller variant (default: %(default)s)")
    p.add_argument("--mpc-solver", choices=solvers, help="the MPC's NLP solver (default: the scenario's [mpc] "
                                                         "solver, rti in the presets)")
    p.add_argument("--quiet", action="store_true", help="no progress, no text summary")
    p.add_argument("--allow-unverified", action="store_true",
                   help="use a design whose a-posteriori LMI check failed (recorded in the design JSON)")


class _DefaultFolder(str):
    """``build --out-dir`` when not given (argparse keeps the default object): the folder of the python kind, which
    ``build --kind native`` replaces by the native kind's (``orchestrator.cosim.DEFAULT_FMU_DIRS``)."""


def _parser() -> argparse.ArgumentParser:
    """The command line's parser; each sub-command's ``--help`` gives every option's default, the presets, the exit
    statuses and examples.  Imported here, not at the top, so that the signal handlers ``main`` installs first are
    in place for these imports too (numpy; nothing heavy)."""
    from fmu_src.design_document import DEFAULT_VARIANT, MPC_SOLVERS, VARIANTS
    from fmu_src.scenario import preset_names as scenario_presets

    from .campaign import preset_names as campaign_presets

    scenarios = scenario_presets()
    common = (scenarios, VARIANTS, DEFAULT_VARIANT, MPC_SOLVERS)
    raw = argparse.RawDescriptionHelpFormatter
    ap = argparse.ArgumentParser(prog="unicycle-cosim", description=__doc__.splitlines()[0],
                                 epilog="Each command's --help gives its options, their defaults, its exit statuses "
                                        "and examples.")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("design", help="run the offline design and write the design JSON", formatter_class=raw,
                       description=_wrap("The offline design (polytope, Lemma 1, LMIs) of one variant for one "
                                         "scenario, written as a design JSON."),
                       epilog=_epilog(_EXIT_STATUS.format(ok="", one="", three=""),
                                      ["design", "design --variant paper --out paper-design.json",
                                       "design --scenario lap --mpc-solver ipopt"]))
    _add_common(p, *common)
    p.add_argument("--out", help="JSON file, in an existing folder (default: results/<scenario>-<variant>/"
                                 "design.json)")
    p.add_argument("--force", action="store_true", help="replace an existing file that is not a design JSON "
                                                          "written by unicycle-cosim")

    p = sub.add_parser("build", help="build the reference, controller and plant FMUs", formatter_class=raw,
                       description=_wrap("The three FMUs of one scenario (the controller carries all three "
                                         "variants' designs; --variant is its start value) and the loop's system "
                                         "files."),
                       epilog=_epilog(_EXIT_STATUS.format(ok="", three="", one=" or a cross-check replay that did "
                                                          "not validate"),
                                      ["build", "build --kind native", "build --out-dir fmus --cross-check xcheck"]))
    _add_common(p, *common)
    p.add_argument("--kind", default="python", choices=FMU_KINDS,
                   help="FMUs to build: python (pythonfmu) or native (C, no Python at run time) (default: "
                        "%(default)s)")
    p.add_argument("--out-dir", default=_DefaultFolder("build/fmus"),
                   help="where the FMUs are written (default: %(default)s, build/fmus-native with --kind native)")
    p.add_argument("--cross-check", metavar="DIR", help="also write fmi-cross-check artifacts of the FMUs into DIR "
                                                       "(fmus/2.0/cs/linux64/unicycle-cosim/<version>/<Model>/), "
                                                       "a folder apart from --out-dir (default: none written)")

    p = sub.add_parser("run", help="run the closed loop (FMU co-simulation by default)", formatter_class=raw,
                       description=_wrap("The closed loop of one scenario and variant: the three FMUs co-simulated "
                                         "in fmpy (built first if missing or stale), or the plain Python loop; writes "
                                         "the results folder and prints a summary."),
                       epilog=_epilog(_EXIT_STATUS.format(ok=" (every constraint held, or --allow-violations)", one="",
                                                          three="  3      a constraint was violated (the results "
                                                                "are still written; 0 with --allow-violations)\n"),
                                      ["run", "run --in-process --stop-time 10 --out results/short",
                                       "run --kind native --master jacobi", "run --scenario lap --variant paper"]))
    _add_common(p, *common)
    p.add_argument("--in-process", action="store_true", help="plain Python loop instead of the FMUs (not with "
                                                             "--kind native)")
    p.add_argument("--kind", default="python", choices=FMU_KINDS,
                   help="FMUs to co-simulate: python (pythonfmu) or native (C, no Python at run time); native needs "
                        "the FMUs, so not with --in-process (default: %(default)s)")
    p.add_argument("--master", default="gauss-seidel", choices=MASTERS,
                   help="co-simulation master algorithm (default: %(default)s)")
    p.add_argument("--stop-time", type=float, help="stop time [s], a whole number of steps (default: the "
                                                   "scenario's, 40 in the presets)")
    p.add_argument("--step", type=float, help="step size [s] (default: the scenario's, 0.001 in the presets)")
    p.add_argument("--out", help="results folder (default: results/<scenario>-<variant>/)")
    p.add_argument("--fmu-dir", help="FMUs to use, built there if missing or stale; apart from --out (default: "
                                     "build/fmus, build/fmus-native with --kind native)")
    p.add_argument("--allow-violations", action="store_true", help="exit 0 even if a constraint is violated")

    p = sub.add_parser("sweep", help="robustness campaign: the cases of a campaign file on Dask workers",
                       formatter_class=raw,
                       description=_wrap("Every case of a Monte-Carlo campaign on Dask workers; results, reproducers "
                                         "and plots in the campaign folder."),
                       epilog=_epilog("""exit status:
  0      every case kept its constraints
  1      a case errored, or a write the file system refused (a full disk; the line names the file)
  2      a bad campaign file or option, or a refused campaign folder (before any case runs)
  3      a case violated a constraint (and none errored)
  130    stopped by SIGINT (Ctrl-C), 143 by SIGTERM: the finished cases stay in the folder, --resume continues""",
                                      ["sweep default --cases 24 --stop-time 5 --workers 2 --out results/small",
                                       "sweep default --cases 24 --stop-time 5 --workers 2 --out results/small "
                                       "--resume",
                                       "sweep my-campaign.toml --scheduler tcp://scheduler-host:8786"]))
    p.add_argument("campaign", metavar="CAMPAIGN",
                   help=f"a campaign TOML file, or a shipped campaign ({', '.join(campaign_presets())})")
    p.add_argument("--variant", choices=VARIANTS, help="run every case with this variant (default: the campaign's "
                                                       "variants)")
    p.add_argument("--engine", choices=ENGINES, help="engine of every case (default: the campaign's)")
    p.add_argument("--cases", type=int, help="number of cases (default: the campaign's)")
    p.add_argument("--seed", type=int, help="the campaign's random seed (default: the campaign file's)")
    p.add_argument("--stop-time", type=float, help="stop time of every case [s] (default: the campaign's)")
    p.add_argument("--workers", type=int, help="local worker processes, one thread each; not with --scheduler "
                                               "(default: the number of CPUs)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler, e.g. tcp://host:8786 (default: "
                                                          "a local cluster)")
    p.add_argument("--out", help="campaign folder (default: results/campaign-<name>/)")
    p.add_argument("--resume", action="store_true", help="keep the finished cases in --out and run the others")
    p.add_argument("--quiet", action="store_true", help="no progress, no report text")

    p = sub.add_parser("check", help="FMI compliance checks on FMUs; exit status 1 when an FMU has problems",
                       formatter_class=raw,
                       description=_wrap("FMI 2.0 compliance checks on any FMU archives or extracted FMU folders, "
                                         "as a matrix of checks by FMU."),
                       epilog=_epilog(f"""exit status:
  0      every FMU passed
  {EXIT_PROBLEMS}      one or more FMUs have problems (how many: the last line on stderr)
  {EXIT_USAGE}      a bad argument, or a JUnit file that may not be written (refused before any check)
  {EXIT_REPORT_UNWRITTEN}    the checks ran, but the file system refused to write the JUnit file (a full disk)
  130    stopped by SIGINT (Ctrl-C), 143 by SIGTERM""",
                                      ["check build/fmus/UnicycleController.fmu",
                                       "check build/fmus/UnicycleController.fmu build/fmus/UnicyclePlant.fmu --hosts "
                                       "--junit check.xml"]))
    p.add_argument("fmus", nargs="+", help="FMU files or extracted FMU folders")
    p.add_argument("--junit", metavar="FILE", help="also write the matrix of checks as JUnit XML (one testcase per "
                                                   "FMU and check) into FILE, in an existing folder (default: none "
                                                   "written)")
    p.add_argument("--hosts", action="store_true", help="also run each FMU in a C host and in libcosim")
    return ap


def _check(args, stop: Stop) -> int:
    """``check``: the matrix of checks (``orchestrator.check.compliance``); exit status (``orchestrator.check``) 0
    when every FMU passed, ``EXIT_PROBLEMS`` when one or more have problems, ``EXIT_USAGE`` for a JUnit file that
    may not be written (refused before any check), ``EXIT_REPORT_UNWRITTEN`` when the file system refuses to write
    the JUnit file after the checks ran, 130/143 when stopped by a signal (``_raise_on_signals``)."""
    from .check.compliance import check_fmus
    from .check.report import ReportFileError, junit_file

    try:
        with _raise_on_signals("while checking the FMUs", stop), contextlib.ExitStack() as stack:
            write = stack.enter_context(junit_file(args.junit)) if args.junit else None
            reports = check_fmus(args.fmus, hosts=args.hosts)
            if write is not None:
                write(reports)
    except (ReportFileError, OutputError) as exc:
        return _fail(EXIT_USAGE, str(exc))
    except WriteError as exc:
        return _fail(EXIT_REPORT_UNWRITTEN, str(exc))
    except Interrupted as exc:
        return _interrupted(exc.where, exc.signum)
    return EXIT_PROBLEMS if any(r.problems for r in reports) else EXIT_OK


@contextlib.contextmanager
def _raise_on_signals(where: str, stop: Stop):
    """SIGINT and SIGTERM raise ``Interrupted(where, signum)`` in the main thread while the block runs (the first
    one only, recorded in ``stop``; the previous handlers are restored after), for work that waits in child
    processes rather than checking a ``Stop``: ``subprocess.run`` kills its child when interrupted, and the
    temporary folders are removed as the exception unwinds.  A stop requested before the block raises at once."""
    stop.check(where)
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        if not stop.requested:
            stop.request(signum)
            raise Interrupted(where, signum)

    previous = {sig: signal.signal(sig, handler) for sig in STOP_SIGNALS}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def _fail(code: int, message: str) -> int:
    one_line = " ".join(str(message).split("\n"))
    print(f"unicycle-cosim: error: {one_line}", file=sys.stderr)
    return code


def _interrupted(where: str, signum: int) -> int:
    """Report a stop by the signal ``signum`` in one line; its exit status, 128 + ``signum``."""
    what = f"interrupted {where}" if where else "interrupted"
    print(f"unicycle-cosim: {what} ({signal.Signals(signum).name})", file=sys.stderr)
    return 128 + signum


#: the options whose value is a path, by their ``argparse`` destination
PATH_OPTIONS = {"out": "--out", "out_dir": "--out-dir", "fmu_dir": "--fmu-dir", "cross_check": "--cross-check",
                "junit": "--junit"}


def main(argv=None) -> int:
    with _stop_on_signals() as stop:  # first of all: a signal during the imports that follow is honoured too
        args = _parser().parse_args(argv)
        for dest, option in PATH_OPTIONS.items():  # '' would otherwise mean the default, or the working directory
            if getattr(args, dest, None) == "":
                return _fail(EXIT_USAGE, f"{option}: the path is empty; give a file or folder name, or leave "
                                         f"{option} out (see --help for its default)")
        if args.command == "check":
            return _check(args, stop)
        with warnings.catch_warnings():
            if args.quiet:
                warnings.simplefilter("ignore")
            return _dispatch(args, stop)


def _dispatch(args, stop: Stop) -> int:
    try:
        from fmu_src.design import DesignError
        from fmu_src.scenario import ScenarioError

        from .api import USER_ERRORS

        if args.command == "design":
            return _design(args, stop)
        if args.command == "run":
            return _run(args, stop)
        if args.command == "sweep":
            return _sweep(args, stop)
        return _build(args, stop)
    except Interrupted as exc:
        return _interrupted(exc.where, exc.signum)
    except USER_ERRORS as exc:
        if isinstance(exc, ScenarioError):
            return _fail(EXIT_USAGE, f"bad scenario: {exc}")
        if isinstance(exc, DesignError):
            return _fail(EXIT_USAGE, f"scenario not designable for this variant: {exc}")
        return _fail(EXIT_USAGE, str(exc))
    except WriteError as exc:  # a full disk: its message names the output and the file
        return _fail(EXIT_FAILURE, str(exc))
    except Exception as exc:  # FMU, solver, numpy or law errors, an unverified design
        if stop.requested:  # e.g. the compiler of an FMU build, stopped by the same Ctrl-C
            return _interrupted("", stop.signum)
        return _fail(EXIT_FAILURE, f"{type(exc).__name__}: {exc}")


def _target(args, sc, name: str = "") -> tuple[Path, Path | None]:
    """The output path the user chose (no root), or the default under ``results/`` (root ``results``)."""
    from .api import RESULTS, default_out

    if args.out is not None:
        return Path(args.out), None
    return default_out(sc, args.variant) / name, RESULTS


def _design(args, stop: Stop) -> int:
    from fmu_src.design import design as make_design

    from .api import resolve_scenario

    sc = resolve_scenario(args.scenario, args.mpc_solver)
    out, root = _target(args, sc, "design.json")
    # a folder is created on the way only for the default path: a typo in --out creates none
    with Staged(out, "design file", root=root, file=True, force=args.force, parents=root is not None) as tmp:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            d = make_design(sc, args.variant, args.allow_unverified)
        stop.check("while designing the controller")
        d.to_json(tmp)
    if not args.quiet:
        for w in caught:
            print(f"warning: {w.message}", file=sys.stderr)
        from .summary import design_text

        print(design_text(d))
        print(out)
    return EXIT_OK


def _build(args, stop: Stop) -> int:
    if args.kind == "native":
        from fmu_src.native.package import build_native as build_all
    else:
        from fmu_src.fmi.package import build_all

    from .api import resolve_scenario
    from .cosim import DEFAULT_FMU_DIRS

    if isinstance(args.out_dir, _DefaultFolder):
        args.out_dir = str(DEFAULT_FMU_DIRS[args.kind])
    sc = resolve_scenario(args.scenario, args.mpc_solver)
    if args.cross_check:  # each folder is replaced as a whole: one inside the other would be lost
        check_apart(args.out_dir, "FMU folder (--out-dir)", args.cross_check, "cross-check folder (--cross-check)")
    Staged(args.out_dir, "FMU folder").check()  # a refusal comes before the step line
    if args.cross_check:
        Staged(args.cross_check, "cross-check folder").check()
    kind = " native" if args.kind == "native" else ""
    with _step(args.quiet, f"building the{kind} FMUs into {args.out_dir}/"):
        paths = build_all(sc, args.variant, Path(args.out_dir), allow_unverified=args.allow_unverified, stop=stop)
    for p in paths:
        print(p)
    if args.cross_check:
        from .crosscheck import write_cross_check

        with _step(args.quiet, f"writing the cross-check artifacts into {args.cross_check}/"):
            verdicts = write_cross_check(sc, args.variant, args.out_dir, args.cross_check, kind=args.kind)
        for model, passed in verdicts.items():
            print(f"{args.cross_check}: {model} {'passed' if passed else 'did NOT pass our replay'}")
        if not all(verdicts.values()):
            return EXIT_FAILURE
    return EXIT_OK


def _run(args, stop: Stop) -> int:
    from fmu_src.design import describe_failures

    from .api import UsageError, horizon, resolve_scenario, run

    sc = resolve_scenario(args.scenario, args.mpc_solver)
    if args.in_process and args.kind != "python":
        raise UsageError(f"--kind {args.kind} needs the FMUs: it cannot be combined with --in-process")
    out, root = _target(args, sc)
    if not args.in_process:
        from .cosim import DEFAULT_FMU_DIRS, packaging

        args.fmu_dir = args.fmu_dir or str(DEFAULT_FMU_DIRS[args.kind])
        check_apart(out, "results folder (--out)", args.fmu_dir, "FMU folder (--fmu-dir)")
    with Staged(out, "results folder", root=root) as folder:  # refused here, before the design and the run
        horizon(sc, args.stop_time, args.step)  # so is a bad --stop-time or --step, before any build
        if not args.in_process:
            package = packaging(args.kind)
            if not package.is_current(sc, args.variant, args.fmu_dir, args.allow_unverified):
                _check_rebuild(args.fmu_dir, sc.name, args.variant)
                kind = " native" if args.kind == "native" else ""
                with _step(args.quiet, f"building the{kind} FMUs into {args.fmu_dir}/ (missing or stale)"):
                    package.ensure_built(sc, args.variant, Path(args.fmu_dir),
                                         allow_unverified=args.allow_unverified, stop=stop)
        desc = f"{'in-process' if args.in_process else 'co-simulation'} {sc.name}/{args.variant}"
        desc += " (native FMUs)" if args.kind == "native" else ""
        with _simulation_bar(args.quiet, desc) as progress, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = run(sc, variant=args.variant, engine="in-process" if args.in_process else "fmpy",
                         master=args.master, stop_time=args.stop_time, step=args.step, fmu_dir=args.fmu_dir,
                         progress=progress, allow_unverified=args.allow_unverified, stop=stop,
                         scratch_beside=Path(out).resolve(), kind=args.kind)
        result.write_into(folder, stop=stop)
    if not result.design.verification["passed"]:
        print(f"unicycle-cosim: warning: unverified design used (--allow-unverified): "
              f"{describe_failures(result.design.verification)}", file=sys.stderr)
    if not args.quiet:
        from .summary import text_summary

        print(text_summary(result.summary))
        print(f"results in {out}/: {', '.join(result.files)}")
    if not result.satisfied:
        c = result.summary["constraints"]
        broken = [f"{k} ({c[k]['violations']} samples, first at t = {c[k]['first_violation_time']:.3f} s, "
                  f"by up to {c[k]['max_violation']:.4g})" for k in ("x", "y", "v", "omega") if c[k]["violations"]]
        print(f"unicycle-cosim: constraint violated: {'; '.join(broken)}", file=sys.stderr)
        return EXIT_OK if args.allow_violations else EXIT_VIOLATION
    return EXIT_OK


def _check_rebuild(fmu_dir: str, scenario: str, variant: str) -> None:
    """Refuse (``OutputError``), before any work, an FMU folder that ``run`` would have to rebuild but may not
    replace; for a folder of FMUs the tool did not write (e.g. copied there by hand) the message says why it would
    rebuild them and how to run them instead."""
    try:
        Staged(fmu_dir, "FMU folder").check()
    except OutputError:
        folder = Path(fmu_dir)
        if not (folder.is_dir() and not owns_folder(folder) and any(folder.glob("*.fmu"))):
            raise
        from fmu_src.fmi.package import STAMP

        why = (f"their {STAMP} does not match" if (folder / STAMP).is_file() else f"there is no {STAMP} beside them")
        raise OutputError(
            f"FMU folder '{fmu_dir}' holds files unicycle-cosim did not write (no {MARKER} marker): FMUs it cannot "
            f"use as they are, since run uses only FMUs whose {STAMP} (written beside them by unicycle-cosim build) "
            f"shows they were built from these sources for scenario {scenario}, variant {variant}, and {why}; it "
            "would rebuild them, but never over files it did not write; to run FMUs you built, copy them with the "
            f"{STAMP} of their build folder, or give --fmu-dir a new or empty folder to build into; nothing was "
            "written") from None


def _sweep(args, stop: Stop) -> int:
    """``sweep``: exit 0 every case kept its constraints, 3 one violated them, 1 one errored, 2 bad input."""
    from .campaign import CampaignError, load
    from .sweep import check_scheduler, exit_status, sweep

    try:
        campaign = load(args.campaign)
        try:
            campaign = campaign.with_overrides(variant=args.variant, engine=args.engine, cases=args.cases,
                                               seed=args.seed, stop_time=args.stop_time)
        except CampaignError as exc:
            return _fail(EXIT_USAGE, f"bad option: {exc}")
        if args.scheduler is not None and args.workers is not None:
            return _fail(EXIT_USAGE, "--workers and --scheduler exclude each other (the cluster has its own workers)")
        if args.scheduler is not None:
            check_scheduler(args.scheduler)
        out, root = (Path(args.out), None) if args.out else (Path("results") / f"campaign-{campaign.name}",
                                                             Path("results"))
        with _campaign_bar(args.quiet, campaign.name) as progress:
            result = sweep(campaign, out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                           root=root, stop=stop, progress=progress,
                           announce=None if args.quiet else lambda text: print(text, file=sys.stderr))
    except CampaignError as exc:
        return _fail(EXIT_USAGE, f"bad campaign: {exc}")
    if not args.quiet:
        from .sweep_report import text_report

        print(text_report(result.document))
        print(f"results in {out}/: {result.table.name}, campaign.json, reproducers/, plots")
    return exit_status(result.document["counts"])


@contextlib.contextmanager
def _campaign_bar(quiet: bool, name: str):
    """A ``progress(done, total, counts)`` callback drawing a bar of the cases done with the counts by outcome on
    stderr; None with ``quiet``."""
    if quiet:
        yield None
        return
    from tqdm import tqdm

    bars = []

    def progress(done: int, total: int, counts: dict) -> None:
        if not bars:
            bars.append(tqdm(total=total, initial=done, desc=f"campaign {name}", unit="case", file=sys.stderr,
                             leave=False))
        bars[0].set_postfix_str(f"ok {counts['ok']}, violated {counts['violated']}, not settled "
                                f"{counts['not settled']}, error {counts['error']}", refresh=False)
        bars[0].update(done - bars[0].n)

    try:
        yield progress
    finally:
        for bar in bars:
            bar.close()


if __name__ == "__main__":
    sys.exit(main())
