"""Command line: ``fem-couette solve|show SCENE``. Knows scenes, files and exit codes; nothing of UFL."""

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


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fem-couette", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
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
    sub.add_parser("show", parents=[common], help="print the resolved scene and derived numbers")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from .solver import ConvergenceError, SolverOptionError

    rank = 0
    try:
        scene = _scene(args)
        if args.command == "show":
            print(json.dumps({"scene": scene.to_dict(), "derived": derived_numbers(scene)}, indent=2,
                             allow_nan=False))
            return 0
        from . import solve
        from ._backend import MPI

        comm = MPI.COMM_WORLD
        rank = comm.rank
        out = args.out or Path("runs") / (scene.name + ("_spinup" if args.command == "spinup" else ""))
        check_output_folder(out)

        def log(message):
            if rank == 0 and not args.quiet:
                print(message, flush=True)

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
