"""unicycle-cosim: design, build, run and check the robust unicycle controller and its FMUs.

Exit status of ``design``, ``build`` and ``run``:

0  ok (for ``run``: every constraint held, or --allow-violations);
1  a failure: an FMU, solver, numpy or control-law error, or a design whose a-posteriori LMI check failed (the
   message names each failing inequality and its margin; --allow-unverified uses the design anyway and records
   it in the design JSON);
2  the user's input: a bad argument, a bad scenario, a scenario the variant cannot be designed for, or a refused
   output path (``orchestrator.api.USER_ERRORS``); checked before any design or simulation starts;
3  ``run`` only: a constraint was violated (the results are still written).

``check`` exits with the number of problems found.  Errors are one line on stderr.

Outputs (``run --out``, default ``results/<scenario>-<variant>``; ``build --out-dir`` and the FMUs ``run
--fmu-dir`` rebuilds; ``design --out``) are written through ``fmu_src.outputs.Staged``: staged beside the target and
swapped in complete; an existing folder is replaced only if this tool wrote it (marker file ``.unicycle-cosim``) or
it is empty, an existing file only if it is a design JSON this tool wrote (or with ``design --force``).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from fmu_src.design import DEFAULT_VARIANT, VARIANTS, DesignError, describe_failures, design as make_design
from fmu_src.outputs import Staged
from fmu_src.scenario import ScenarioError

from .api import MASTERS, RESULTS, USER_ERRORS, default_out, resolve_scenario, run

EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_VIOLATION = 0, 1, 2, 3


def _progress_bar(quiet: bool, desc: str):
    if quiet:
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=100, desc=desc, unit="%", leave=False, file=sys.stderr,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed}<{remaining}")
    state = {"last": 0}

    def update(done, total):
        pct = int(100 * done / max(total, 1))
        if pct > state["last"]:
            bar.update(pct - state["last"])
            state["last"] = pct

    return update, bar.close


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="paper", help="preset name or TOML file (default: paper)")
    p.add_argument("--variant", default=DEFAULT_VARIANT, choices=VARIANTS, help="controller variant")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no text summary")
    p.add_argument("--allow-unverified", action="store_true",
                   help="use a design whose a-posteriori LMI check failed (recorded in the design JSON)")


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="unicycle-cosim", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("design", help="run the offline design and write the design JSON")
    _add_common(p)
    p.add_argument("--out", help="JSON file (default: results/<scenario>-<variant>/design.json)")
    p.add_argument("--force", action="store_true", help="replace an existing file that is not a design JSON "
                                                          "written by unicycle-cosim")

    p = sub.add_parser("build", help="build the reference, controller and plant FMUs")
    _add_common(p)
    p.add_argument("--out-dir", default="build/fmus", help="where the FMUs are written (default: build/fmus)")

    p = sub.add_parser("run", help="run the closed loop (FMU co-simulation by default)")
    _add_common(p)
    p.add_argument("--in-process", action="store_true", help="plain Python loop instead of the FMUs")
    p.add_argument("--master", default="gauss-seidel", choices=MASTERS, help="co-simulation master algorithm")
    p.add_argument("--stop-time", type=float, help="override the scenario's stop time [s]")
    p.add_argument("--step", type=float, help="override the scenario's step size [s]")
    p.add_argument("--out", help="results folder (default: results/<scenario>-<variant>/)")
    p.add_argument("--fmu-dir", default="build/fmus", help="FMUs to use (built if missing or stale)")
    p.add_argument("--allow-violations", action="store_true", help="exit 0 even if a constraint is violated")

    p = sub.add_parser("check", help="FMI compliance checks on FMUs; exit status = number of problems")
    p.add_argument("fmus", nargs="+", help="FMU files")
    return ap


def _fail(code: int, message: str) -> int:
    one_line = " ".join(str(message).split("\n"))
    print(f"unicycle-cosim: error: {one_line}", file=sys.stderr)
    return code


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    with warnings.catch_warnings():
        if getattr(args, "quiet", False):
            warnings.simplefilter("ignore")
        return _dispatch(args)


def _dispatch(args) -> int:
    try:
        if args.command == "design":
            return _design(args)
        if args.command == "run":
            return _run(args)
        if args.command == "build":
            from fmu_src.fmi.package import build_all

            sc = resolve_scenario(args.scenario)
            update, close = _progress_bar(args.quiet, "building FMUs")
            try:
                paths = build_all(sc, args.variant, Path(args.out_dir), progress=update,
                                  allow_unverified=args.allow_unverified)
            finally:
                close()
            for p in paths:
                print(p)
            return EXIT_OK
        if args.command == "check":
            from .compliance import check_fmus

            return min(check_fmus(args.fmus), 255)
    except USER_ERRORS as exc:
        if isinstance(exc, ScenarioError):
            return _fail(EXIT_USAGE, f"bad scenario: {exc}")
        if isinstance(exc, DesignError):
            return _fail(EXIT_USAGE, f"scenario not designable for this variant: {exc}")
        return _fail(EXIT_USAGE, str(exc))
    except Exception as exc:  # FMU, solver, numpy or law errors, an unverified design
        return _fail(EXIT_FAILURE, f"{type(exc).__name__}: {exc}")
    return EXIT_OK


def _target(args, sc, name: str = "") -> tuple[Path, Path | None]:
    """The output path the user chose (no root), or the default under ``results/`` (root ``results``)."""
    if args.out:
        return Path(args.out), None
    return default_out(sc, args.variant) / name, RESULTS


def _design(args) -> int:
    sc = resolve_scenario(args.scenario)
    out, root = _target(args, sc, "design.json")
    with Staged(out, "design file", root=root, file=True, force=args.force) as tmp:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            d = make_design(sc, args.variant, args.allow_unverified)
        d.to_json(tmp)
    if not args.quiet:
        for w in caught:
            print(f"warning: {w.message}", file=sys.stderr)
        ism, lm = d.ismc, d.lmi
        print(f"variant {d.variant}: vbar_d {d.reference_bounds['v_d_max']:.4f}, wbar_d "
              f"{d.reference_bounds['omega_d_max']:.4f}, F_max {ism['F_max']:.4f}, A_max {ism['A_max']:.4f}, "
              f"Lemma 1 {'holds' if ism['lemma1_holds'] else 'fails'}; LMI {lm['solver']} {lm['status']} "
              f"check {'passed' if lm['check']['passed'] else 'FAILED'}, beta {lm['beta']:.4g}")
        print(out)
    return EXIT_OK


def _run(args) -> int:
    sc = resolve_scenario(args.scenario)
    out, root = _target(args, sc)
    with Staged(out, "results folder", root=root) as folder:  # refused here, before the design and the run
        if not args.in_process and not args.quiet:
            from fmu_src.fmi.package import is_current

            if not is_current(sc, args.variant, args.fmu_dir, args.allow_unverified):
                print(f"building the FMUs into {args.fmu_dir}/ (missing or stale)", file=sys.stderr)
        update, close = _progress_bar(args.quiet, f"{'in-process' if args.in_process else 'co-simulation'} "
                                                  f"{sc.name}/{args.variant}")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                result = run(sc, variant=args.variant, engine="in-process" if args.in_process else "fmpy",
                             master=args.master, stop_time=args.stop_time, step=args.step, fmu_dir=args.fmu_dir,
                             progress=update, allow_unverified=args.allow_unverified)
        finally:
            close()
        result.write_into(folder)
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


if __name__ == "__main__":
    sys.exit(main())
