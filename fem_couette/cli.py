"""Command line: ``fem-couette solve|spinup|converge|sweep|coulomb|show SCENE``. Knows scenes, files and exit
codes; nothing of UFL."""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
from pathlib import Path

from .scene import SceneError, derived_numbers, load_scene

EXIT_INPUT = 2  # a bad scene, key, value or file
EXIT_CONVERGENCE = 3  # Newton (or the pressure fixed point) failed
EXIT_INTERRUPTED = 130  # Ctrl-C (a sweep keeps its finished cases)


def petsc_options(text: str | None) -> dict:
    """"-snes_monitor -snes_linesearch_type l2" -> {"snes_monitor": "", "snes_linesearch_type": "l2"}."""
    options, tokens = {}, shlex.split(text or "")
    i = 0
    while i < len(tokens):
        if not tokens[i].startswith("-"):
            raise SceneError(f"--petsc: expected an option starting with '-', got {tokens[i]!r}")
        key = tokens[i].lstrip("-")
        if i + 1 < len(tokens) and not tokens[i + 1].startswith("-"):
            options[key], i = tokens[i + 1], i + 2
        else:
            options[key], i = "", i + 1
    return options


def _scene(args):
    scene = load_scene(args.scene, args.set)
    if getattr(args, "petsc", None):
        scene.solver.petsc_options.update(petsc_options(args.petsc))
    return scene


class _Parser(argparse.ArgumentParser):
    """argparse with the one-line error of every other bad input (usage stays under --help)."""

    def error(self, message):
        self.exit(EXIT_INPUT, f"fem-couette: error: {' '.join(message.splitlines())} (see fem-couette --help)\n")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="fem-couette", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("scene", type=Path, help="scene file (TOML)")
    common.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scene key, e.g. --set geometry.fill_height=0.12 (repeatable)")
    solve = sub.add_parser("solve", parents=[common], help="steady solve; writes DIR/solution.xdmf, results.json, omega.png")
    solve.add_argument("--out", type=Path, help="output folder (default runs/<scene name>)")
    solve.add_argument("--petsc", help='raw PETSc options, e.g. "-snes_monitor -snes_linesearch_type l2"')
    solve.add_argument("--quiet", action="store_true", help="no progress lines")
    spin = sub.add_parser("spinup", parents=[common],
                          help="time-dependent solve from rest to the steady state (scene section [spinup]); "
                               "writes DIR/spinup.xdmf (time series), history.csv, solution.xdmf, results.json")
    spin.add_argument("--out", type=Path, help="output folder (default runs/<scene name>_spinup)")
    spin.add_argument("--petsc", help="raw PETSc options")
    spin.add_argument("--quiet", action="store_true", help="no progress lines")
    conv = sub.add_parser("converge", parents=[common],
                          help="mesh-refinement (and regularisation) convergence study of the quantities of interest")
    conv.add_argument("--degrees", default="1,2", help="element degrees, e.g. 1,2,3 (default 1,2)")
    conv.add_argument("--levels", type=int, default=3, help="meshes per degree, h halving (default 3)")
    conv.add_argument("--regularisation", help="regularisation sizes on the finest mesh, e.g. 1e-2:1e-6 (decades)")
    conv.add_argument("--adaptive", type=int, nargs="?", const=4, default=0, metavar="STEPS",
                      help="also refine adaptively from the coarsest mesh, STEPS times (default 4)")
    conv.add_argument("--out", type=Path, help="output folder (default runs/<scene name>_convergence)")
    conv.add_argument("--quiet", action="store_true", help="no progress lines")
    sweep = sub.add_parser("sweep", parents=[common],
                           help="vary scene keys over lists or ranges, each case warm-started from its neighbour; "
                                "resumable; writes DIR/sweep.{csv,json,xdmf} and DIR/cases/")
    sweep.add_argument("--vary", action="append", default=[], metavar="KEY=VALUES",
                       help="e.g. geometry.fill_height=0.39:0.84:0.01*R_s (a:b:step, b included; a,b,c; units *R_s, "
                            "*d); repeat for the Cartesian product, the warm-start chain runs along the last key")
    sweep.add_argument("--out", type=Path, help="output folder (default runs/<scene name>_sweep)")
    sweep.add_argument("--processes", type=int, default=1, metavar="N",
                       help="N chains in N processes (contiguous chunks of the cases; default 1)")
    sweep.add_argument("--cold", action="store_true", help="solve every case from rest")
    sweep.add_argument("--petsc", help="raw PETSc options")
    sweep.add_argument("--quiet", action="store_true", help="no progress lines")
    coul = sub.add_parser("coulomb", parents=[common],
                          help="rate-independent narrow-band model (Unger et al. 2004) for the scene's surface "
                               "pressure and outer radius: switch height, coexistence range; writes "
                               "DIR/coulomb.{json,csv,png}")
    coul.add_argument("--out", type=Path, help="output folder (default runs/<scene name>_coulomb)")
    coul.add_argument("--heights", default="0.1:1.5:0.01", metavar="VALUES",
                      help="H/R_s of the scan, a:b:step or a,b,c (default 0.1:1.5:0.01)")
    coul.add_argument("--quiet", action="store_true", help="no progress lines")
    sub.add_parser("show", parents=[common], help="print the resolved scene and derived numbers")
    rep = sub.add_parser("reproduce", help="every result of Jop, PRE 77, 032301 (2008): sweeps, figures, "
                                           "OUT/REPORT.md (resumable: the sweeps are stored under OUT/sweeps)")
    rep.add_argument("--out", type=Path, default=Path("paper"), help="output folder (default paper/)")
    rep.add_argument("--quick", action="store_true", help="coarse P1 mesh, few cases, no error bars (CI, < 3 min)")
    rep.add_argument("--processes", type=int, default=2, help="sweep worker processes (default 2)")
    rep.add_argument("--quiet", action="store_true", help="no progress lines")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args, extra = parser.parse_known_args(argv)
    # PETSc users write options as they are: fem-couette solve SCENE -snes_monitor -snes_linesearch_type l2
    if extra and (args.command in ("show", "coulomb") or any(t.startswith("--") for t in extra)
                  or not extra[0].startswith("-")):
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    if extra:
        args.petsc = " ".join(filter(None, [getattr(args, "petsc", None), shlex.join(extra)]))
    from .solver import ConvergenceError, SolverOptionError

    rank = 0
    try:
        if args.command == "reproduce":
            return _reproduce(args)
        scene = _scene(args)
        if args.command == "show":
            print(json.dumps({"scene": scene.to_dict(), "derived": derived_numbers(scene)}, indent=2,
                             allow_nan=False))
            return 0
        from . import solve
        from ._backend import MPI

        comm = MPI.COMM_WORLD
        rank = comm.rank
        suffix = {"spinup": "_spinup", "converge": "_convergence", "sweep": "_sweep",
                  "coulomb": "_coulomb"}.get(args.command, "")
        out = args.out or Path("runs") / (scene.name + suffix)
        if args.command == "sweep":
            from . import sweep

            vary = [sweep.parse_vary(text, scene) for text in args.vary]
            cases = sweep.plan(scene, vary, not args.cold, args.processes)  # every case valid, before any work
        check_output_folder(out)

        def log(message):
            if rank == 0 and not args.quiet:
                print(message, flush=True)

        if args.command == "sweep":
            return _sweep(args, scene, vary, len(cases), comm, out, log)
        if args.command == "coulomb":
            return _coulomb(args, scene, comm, out, log)
        if args.command == "converge":
            return _converge(args, scene, comm, out, log)
        if args.command == "spinup":
            from .transient import spinup

            result = spinup(scene, comm, out=out, log=log)
            q = result.solution.qoi
            log(f"{scene.name}: {'steady' if result.steady else 'NOT steady'} at t = {result.history[-1]['t']:.4g} s "
                f"after {result.accepted} steps ({result.rejected} rejected), {result.newton_iterations} Newton "
                f"iterations, {result.wall_time:.1f} s; omega_p = {q['precession']:.4f} -> {out}")
            return 0
        sol = solve(scene, comm, log=log)
        sol.write(out)
        q = sol.qoi
        band = q["surface_band"] or q["axis_band"]
        log(f"{scene.name}: {q['regime']}, omega_p = {q['precession']:.4f}"
            + (f", band centre {band['centre/R_s']:.4f} R_s, width {band['width/R_s']:.4f} R_s" if band else "")
            + f", torque {q['torque']['reaction']:.5g} N m; {sol.dofs} dofs, "
            f"{sol.continuation.iterations} Newton iterations, {sol.timings.total:.1f} s -> {out}")
        return 0
    except (SceneError, SolverOptionError) as err:
        return _fail(rank, err, EXIT_INPUT)
    except ConvergenceError as err:
        return _fail(rank, err, EXIT_CONVERGENCE)
    except OSError as err:
        return _fail(rank, f"{err.strerror or err}: {err.filename or ''}".rstrip(": "), EXIT_INPUT)


def _reproduce(args) -> int:
    from . import reproduce
    from ._backend import MPI

    if args.processes < 1:
        raise SceneError(f"--processes {args.processes}: must be at least 1")
    check_output_folder(args.out)
    rank = MPI.COMM_WORLD.rank

    def log(message):
        if rank == 0 and not args.quiet:
            print(message, flush=True)

    results = reproduce.run(args.out, quick=args.quick, processes=args.processes, log=log)
    t = results["transition"]["0.16"]
    fine = t[max(k for k in t if k.startswith("L"))]
    log(f"transition at 0.16 rad/s: omega_p = 0.5 at H/R_s = {fine['centre']}, width {fine['width']}; "
        f"-> {args.out / 'REPORT.md'}")
    return 0


def _converge(args, scene, comm, out, log) -> int:
    from . import convergence

    try:
        degrees = tuple(int(d) for d in args.degrees.split(","))
        regularisations = convergence.parse_range(args.regularisation) if args.regularisation else []
    except ValueError:
        raise SceneError(f"--degrees {args.degrees!r} / --regularisation {args.regularisation!r}: "
                         "expected e.g. --degrees 1,2 --regularisation 1e-2:1e-6") from None
    if not all(d in (1, 2, 3) for d in degrees) or args.levels < 2:
        raise SceneError(f"--degrees {args.degrees!r} --levels {args.levels}: degrees 1-3 and at least 2 levels")
    if any(not eps > 0 for eps in regularisations):
        raise SceneError(f"--regularisation {args.regularisation!r}: sizes must be positive")
    if not 0 <= args.adaptive <= 20:
        raise SceneError(f"--adaptive {args.adaptive}: 0 to 20 refinement steps")
    study = convergence.run(scene, degrees, args.levels, regularisations, comm, log=log,
                            adaptive_steps=args.adaptive)
    convergence.write(study, out, comm)
    for name, ref in study.reference.items():
        if ref["value"] is not None:
            order = study.richardson[degrees[-1]][name]["order"]
            log(f"{name}: {ref['value']:.6g} +- {ref['error'] if ref['error'] is not None else float('nan'):.2g} "
                f"({ref['source']}" + (f", observed order {order:.2f})" if order else ")"))
    log(f"-> {out}")
    return 0


def _sweep(args, scene, vary, total, comm, out, log) -> int:
    from . import sweep

    try:
        rows = sweep.run(scene, vary, out, processes=args.processes, warm=not args.cold, comm=comm, log=log)
    except sweep.Interrupted as err:
        return _fail(comm.rank, err, EXIT_INTERRUPTED)
    failed = [row for row in rows if not row["converged"]]
    iterations = sum(row["newton_iterations"] or 0 for row in rows)
    log(f"{scene.name}: {len(rows)} cases, {len(rows) - len(failed)} converged, {iterations} Newton iterations, "
        f"{sum(row['wall_s'] or 0 for row in rows):.1f} s of solves -> {out}/sweep.csv, sweep.json, sweep.xdmf")
    if failed:
        first = failed[0]
        values = ", ".join(f"{k}={v}" for k, v in first["values"].items())
        return _fail(comm.rank, f"{len(failed)} of {total} cases did not converge (first: case {first['index']}, "
                                f"{values}: {(first['diagnosis'] or '')[:300]}); see {out / 'sweep.csv'}",
                     EXIT_CONVERGENCE)
    return 0


def _coulomb(args, scene, comm, out, log) -> int:
    from . import companion, sweep

    heights = sweep.parse_values(args.heights, f"--heights {args.heights}")
    if any(not h > 0 for h in heights):
        raise SceneError(f"--heights {args.heights}: H/R_s must be positive")
    study = companion.coulomb_study(scene, heights, out, comm, log=log)
    low_high = study["coexistence"]
    switch = study["switch_height"]

    def say(message):  # the answer, printed even with --quiet
        if comm.rank == 0:
            print(message, flush=True)

    say(f"{scene.name}: switch height H/R_s = {switch:.6f}" if switch is not None else
        f"{scene.name}: no switch height ({study['note']})")
    say(f"coexistence of open and closed minima: {low_high['low']:.6f} < H/R_s < {low_high['high']:.6f}"
        if low_high and low_high["low"] < low_high["high"] else f"no coexistence range ({study['note']})")
    say(f"scene H/R_s = {study['height_ratio']:.4f}: the {study['selected']} band is selected "
        f"(p_surface / (phi rho_s g R_s) = {study['surface_pressure']:.4g}, R_o/R_s = {study['outer_radius']:.4g}) "
        f"-> {out}/coulomb.json, coulomb.csv, coulomb.png")
    return 0


def check_output_folder(out: Path) -> None:
    """Refuse, before any work, an output that is a file or whose nearest existing parent is read-only."""
    if out.exists() and not out.is_dir():
        raise SceneError(f"--out {out}: exists and is not a folder")
    parent = out.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not os.access(parent, os.W_OK | os.X_OK):
        raise SceneError(f"--out {out}: cannot write in {parent}")


def _fail(rank: int, err, code: int) -> int:
    if rank == 0:
        message = " ".join(str(err).splitlines())  # one line, whatever a key or a PETSc message held
        print(f"fem-couette: error: {message}", file=sys.stderr, flush=True)
    return code


def run() -> None:
    sys.exit(main())


if __name__ == "__main__":
    run()
