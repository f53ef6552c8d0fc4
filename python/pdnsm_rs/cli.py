"""The ``pdnsm`` command (also ``python -m pdnsm_rs``), docs/design.md §4.1.

Exit codes: 0 success; 2 bad input (deck, mesh, time step, a checkpoint that does not fit the
deck, an output directory that cannot be written: a DeckError, message on stderr, no traceback);
1 failed run (instability, a results file that could not be written mid-run, any other error; for
``pdnsm sweep``: any run failed, the last line says how many);
130 interrupted by SIGINT (Ctrl-C), 143 by SIGTERM (128 + the signal number; results and a
checkpoint are written, ``pdnsm run DECK --resume DIR`` continues). Set the environment variable
PDNSM_DEBUG=1 to get full tracebacks of unexpected errors.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import traceback
from pathlib import Path
from typing import Optional, Sequence

__all__ = ["main", "entry", "build_parser"]

_DESCRIPTION = """\
pdnsm-rs: cracking in structures with bond-based peridynamics (PD) coupled to the numerical
substructure method (NSM), after Sun, Li, Gu & Ou. A run reads a TOML deck (reference: docs/deck.md;
examples: examples/case1.toml ...) and writes a results directory (summary.json, history.csv,
final_state.npz, fields.pvd, load_displacement.png, damage.png).
"""

_EPILOG = """\
examples:
  pdnsm validate examples/case1.toml          check a deck, print what it describes
  pdnsm run examples/case1.toml               run it into results/case1/
  pdnsm run examples/case1.toml --method fe   the linear-elastic master alone (a quick reference)
  pdnsm run examples/case1.toml --resume results/case1   continue from its checkpoint.npz
  pdnsm plot results/case1                    redraw the figures of a results directory
  pdnsm sweep examples/case1.toml --set peridynamics.critical_stretch=6e-5,8e-5,1e-4 --jobs 2
                                              three runs, 2 at a time, into results/case1_sweep/
  pdnsm bench --grid 200x200 --steps 50 --json

exit codes: 0 ok, 2 bad deck, 1 failed run, 130 interrupted (SIGINT), 143 terminated (SIGTERM).
PDNSM_DEBUG=1 shows tracebacks.
"""


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def _grid(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m or int(m.group(1)) < 1 or int(m.group(2)) < 1:
        raise argparse.ArgumentTypeError(f"expected NXxNY such as 200x200, got {text!r}")
    return int(m.group(1)), int(m.group(2))


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of ``pdnsm`` (exposed for documentation and tests)."""
    p = argparse.ArgumentParser(
        prog="pdnsm",
        description=_DESCRIPTION,
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    try:
        from pdnsm_rs import __version__

        p.add_argument("--version", action="version", version=f"pdnsm-rs {__version__}")
    except Exception:  # pragma: no cover - the core is missing: --version is not essential
        pass
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    r = sub.add_parser(
        "run",
        help="run a deck and write its results directory",
        description="Validate DECK, build the model, run it and write the results directory "
        "(summary.json, history.csv, final_state.npz, fields.pvd + fields/*.vtu if output.vtk, "
        "figures if output.plots). Ctrl-C (SIGINT) or SIGTERM stops cleanly: what was recorded is "
        "written with a checkpoint.npz, exit 130 / 143; --resume continues from it.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    r.add_argument("deck", metavar="DECK", help="the TOML deck (see docs/deck.md)")
    r.add_argument(
        "--out",
        metavar="DIR",
        help="results directory (default: output.directory of the deck, else results/<deck stem>)",
    )
    r.add_argument(
        "--method",
        choices=("nsm", "pdfem", "fullpd", "fe"),
        help="override analysis.method (nsm: PD-NSM; pdfem: PD-FE coupling; fullpd: all PD; "
        "fe: linear-elastic master only)",
    )
    r.add_argument(
        "--threads",
        type=_positive_int,
        metavar="N",
        help="worker threads (default: analysis.threads of the deck, else all cores)",
    )
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument(
        "--resume",
        metavar="DIR",
        help="continue the run whose results directory DIR holds a checkpoint.npz (written every "
        "output.checkpoint_every records and on interrupt); the deck must be unchanged "
        "(only output.directory and analysis.threads may differ); DIR stays the results directory "
        "unless --out is given",
    )
    r.add_argument(
        "--max-steps",
        type=_positive_int,
        metavar="N",
        help="override analysis.max_steps (e.g. to extend a finished run with --resume)",
    )

    v = sub.add_parser(
        "validate",
        help="check a deck without running it",
        description="Parse and check DECK; print a one-paragraph summary of the model (exit 0) or "
        "every problem found, one per line naming the file and the key (exit 2).",
    )
    v.add_argument("deck", metavar="DECK", help="the TOML deck")
    v.add_argument("--method", choices=("nsm", "pdfem", "fullpd", "fe"), help="check as this method")

    pl = sub.add_parser(
        "plot",
        help="(re)draw the figures of a results directory",
        description="Draw load_displacement.png and damage.png from the files of a results "
        "directory written by 'pdnsm run'.",
    )
    pl.add_argument("dir", metavar="DIR", help="a results directory")
    pl.add_argument(
        "--x",
        action="append",
        metavar="COLUMN",
        help="draw the load against this history column (displacement, or an [[observe]] name such "
        "as cmod) into load_COLUMN.png; repeatable; default: every one",
    )

    sw = sub.add_parser(
        "sweep",
        help="run a deck over the product of some keys' values (a parameter study)",
        description="Run DECK once for every combination of the --set values, each run as its own "
        "'pdnsm run --threads 1' process, N at a time. Every run's deck is validated first (a bad "
        "key or value: exit 2, nothing runs). Writes one results directory per run (named by its "
        "values), sweep.csv (one row per run: the values, the summary's loads, steps, wall time, "
        "status) and sweep.png. A failing run does not stop the others; exit 1 if any failed. "
        "Ctrl-C stops every run cleanly (each writes its checkpoint); --resume skips the finished "
        "runs and continues the interrupted ones.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sw.add_argument("deck", metavar="DECK", help="the TOML deck")
    sw.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="a deck key (dotted, [i] for arrays of tables: load[0].increment) and its values, read "
        "as TOML values (a bare word is a string): peridynamics.critical_stretch=6e-5,8e-5; "
        "repeat for more keys (the product is run)",
    )
    sw.add_argument("--jobs", type=_positive_int, metavar="N", help="runs at a time (default: the cores)")
    sw.add_argument("--out", metavar="DIR", help="sweep directory (default: results/<deck stem>_sweep)")
    sw.add_argument("--resume", action="store_true", help="skip finished runs, continue interrupted ones")
    sw.add_argument("--max-steps", type=_positive_int, metavar="N", help="override analysis.max_steps of every run")
    sw.add_argument("--quiet", action="store_true", help="no progress bar, no line per run")
    sw.add_argument(
        "--mpi",
        action="store_true",
        help="hand the runs to mpi4py.futures (under mpirun: mpirun -n K pdnsm sweep ... --mpi); "
        "needs mpi4py",
    )

    b = sub.add_parser(
        "bench",
        help="measure the PD bond-force throughput",
        description="PD bond-force throughput on a square particle grid (horizon 3 dx, constant "
        "kernel, all bonds intact). Reports particles, bonds (unique pairs), seconds_per_step, "
        "bond_updates_per_second = bonds x steps / seconds, threads.",
    )
    b.add_argument("--grid", type=_grid, default=(200, 200), metavar="NXxNY", help="default 200x200")
    b.add_argument("--steps", type=_positive_int, default=50, metavar="N", help="default 50")
    b.add_argument("--threads", type=_positive_int, metavar="N", help="worker threads (default: all cores)")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def _err(msg: str) -> None:
    """A message on stderr (under MPI from rank 0 only: the ranks run the same loop)."""
    from pdnsm_rs import mpi

    if mpi.is_root():
        print(msg, file=sys.stderr)


def _load(path: str, method: Optional[str]):
    from pdnsm_rs.deck import load_deck

    deck = load_deck(path, method=method)
    for w in deck.warnings():
        _err(f"pdnsm: warning: {w}")
    return deck


def _cmd_validate(args: argparse.Namespace) -> int:
    deck = _load(args.deck, args.method)
    print(f"{args.deck}: OK")
    print(deck.summary())
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from pdnsm_rs import mpi

    world = mpi.init()  # under mpirun/srun: MPI_Init once, before anything prints
    deck = _load(args.deck, args.method)
    resume = getattr(args, "resume", None)
    if args.out:
        out = Path(args.out)
    elif resume:
        out = None  # the resumed directory
    else:
        out = deck.output_dir()
    threads = args.threads if args.threads is not None else deck.analysis.threads
    import importlib

    # the module, not the pdnsm_rs.run function that __init__ may export under the same name
    run_mod = importlib.import_module("pdnsm_rs.run")

    extra = {}  # only when given: keeps run() callers with the docs/design.md §4.4 signature working
    if getattr(args, "max_steps", None) is not None:
        extra["max_steps"] = args.max_steps
    if resume:
        extra["resume"] = resume
    from pdnsm_rs.errors import OutputError

    try:
        progress = not args.quiet and mpi.is_root()
        result = run_mod.run(deck, out=out, progress=progress, threads=threads, **extra)
    except OutputError as exc:
        where = Path(resume) if (resume and out is None) else out
        ck = Path(where) / "checkpoint.npz" if where is not None else None
        _err(f"pdnsm: {exc}")
        if ck is not None and ck.exists():
            _err(f"pdnsm: the results so far and the last checkpoint {ck} are kept; make room, then "
                 f"continue with: pdnsm run {args.deck} --resume {where}")
        return 1
    except KeyboardInterrupt as exc:
        where = Path(resume) if (resume and out is None) else out
        ck = Path(where) / "checkpoint.npz" if where is not None else None
        if ck is not None and ck.exists():
            _err(f"pdnsm: checkpoint written to {ck}; continue with: pdnsm run {args.deck} --resume {where}")
        raise exc
    if not args.quiet and (world is None or world.root):
        s = getattr(result, "summary", None) or {}
        where = getattr(result, "out", out)
        from pdnsm_rs.summary import brief

        line = brief(s, ("steps", "final_load", "elastic_limit_load", "ultimate_load", "failure_mode"))
        print(f"results in {where}" + (f" ({line})" if line else ""))
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    import importlib

    sweep_mod = importlib.import_module("pdnsm_rs.sweep")
    from pdnsm_rs.deck import load_deck
    from pdnsm_rs.errors import DeckError

    if not args.sets:
        raise DeckError("pdnsm sweep: give at least one --set KEY=V1,V2,...")
    params = sweep_mod.parse_set(args.sets)
    deck = load_deck(args.deck)
    import contextlib

    out = Path(args.out) if args.out else sweep_mod.default_out(deck)
    with sweep_mod.mpi_executor() if args.mpi else contextlib.nullcontext() as executor:
        if args.mpi and executor is None:  # an MPI worker rank: it has served the runs
            return 0
        try:
            rows = sweep_mod.sweep(
                deck,
                params,
                jobs=args.jobs,
                out=args.out,
                resume=args.resume,
                max_steps=args.max_steps,
                progress=not args.quiet,
                executor=executor,
                echo=None if args.quiet else print,
            )
        except KeyboardInterrupt:
            again = " ".join(
                ["pdnsm sweep", args.deck, *(f"--set {x}" for x in args.sets), "--out", str(out)]
                + ([f"--max-steps {args.max_steps}"] if args.max_steps else [])
            )
            _err(f"pdnsm sweep: stopped; the running runs wrote their checkpoints; continue with: {again} --resume")
            raise
    rows = rows.to_dict("records") if hasattr(rows, "to_dict") else rows
    failed = sum(1 for r in rows if r.get("status") != "ok")
    if failed:
        print(f"pdnsm sweep: {failed} of {len(rows)} runs failed (see {out / 'sweep.csv'})", file=sys.stderr)
        return 1
    if not args.quiet:
        print(f"pdnsm sweep: all {len(rows)} runs ok; {out / 'sweep.csv'}, {out / 'sweep.png'}")
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    d = Path(args.dir)
    if not d.is_dir():
        from pdnsm_rs.errors import DeckError

        raise DeckError(f"{d}: not a results directory")
    import importlib

    plot = importlib.import_module("pdnsm_rs.plot")
    try:
        written = plot.plot_results(d, x=args.x)
    except ValueError as e:
        from pdnsm_rs.errors import DeckError

        raise DeckError(str(e)) from None
    for f in written or []:
        print(f)
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    import importlib

    bench = importlib.import_module("pdnsm_rs.bench")
    nx, ny = args.grid
    res = bench.bench(nx, ny, args.steps, args.threads)
    if args.json:
        print(json.dumps(res))
    else:
        print(
            f"{res.get('particles')} particles, {res.get('bonds')} bonds, "
            f"{res.get('seconds_per_step', float('nan')):.4g} s/step, "
            f"{res.get('bond_updates_per_second', float('nan')):.4g} bond updates/s, "
            f"{res.get('threads')} thread(s)"
        )
    return 0


_COMMANDS = {
    "run": _cmd_run,
    "validate": _cmd_validate,
    "sweep": _cmd_sweep,
    "plot": _cmd_plot,
    "bench": _cmd_bench,
}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the CLI with ``argv`` (default sys.argv[1:]); returns the exit code.

    Under MPI (issue 15) the ranks of a run meet the same errors at the same step (the core
    exchanges them), and rank 0 reports them with the usual exit code; the other ranks then exit
    0 quietly. An error of one rank alone (a file it could not write, an unexpected one) keeps its
    exit code, so that the launcher ends the whole job at once instead of leaving the others
    waiting in an exchange."""
    code, local = _main(argv)
    from pdnsm_rs import mpi

    w = mpi.world()
    if w is not None and not w.root and code != 0 and not local:
        return 0
    return code


def _main(argv: Optional[Sequence[str]]) -> tuple[int, bool]:
    """:func:`main`'s work: (exit code, whether the error was this process's alone)."""
    parser = build_parser()
    try:
        args = parser.parse_args(None if argv is None else list(argv))
    except SystemExit as exc:  # --help (0) or a usage error (argparse's 2)
        return (int(exc.code) if isinstance(exc.code, int) else 2), False
    debug = os.environ.get("PDNSM_DEBUG", "") not in ("", "0")
    try:
        from pdnsm_rs.errors import DeckError, InterruptedError, PdnsmError
    except Exception as exc:  # pragma: no cover - broken install
        _err(f"pdnsm: cannot import the pdnsm_rs core: {exc}")
        return 1, True
    try:
        return _COMMANDS[args.command](args), False
    except DeckError as exc:
        _err(str(exc))
        return 2, False
    except InterruptedError as exc:
        _err(f"pdnsm: interrupted{': ' + str(exc) if str(exc) else ''}")
        return 130, False
    except KeyboardInterrupt as exc:
        code = getattr(exc, "exit_code", 130)
        name = getattr(exc, "signame", "SIGINT")
        _err(f"pdnsm: interrupted by {name}")
        return int(code), False
    except PdnsmError as exc:
        if debug:
            traceback.print_exc()
        _err(f"pdnsm: {type(exc).__name__}: {exc}")
        return 1, False
    except OSError as exc:  # a file that could not be written outside a run's loop (a full disk)
        if debug:
            traceback.print_exc()
        where = f"cannot write {exc.filename}: " if exc.filename else ""
        _err(f"pdnsm: {where}{exc.strerror or exc}")
        return 1, True
    except Exception as exc:
        if debug:
            traceback.print_exc()
        msg = str(exc).splitlines()[0] if str(exc) else ""
        _err(f"pdnsm: unexpected error: {type(exc).__name__}: {msg} (PDNSM_DEBUG=1 for a traceback)")
        return 1, True


def entry() -> None:
    """Console-script entry point: ``sys.exit(main())``."""
    sys.exit(main())
