"""Command line: ``fem-couette solve|spinup|converge|sweep|coulomb|reproduce|show``. Knows scenes, files, signals
and exit codes (EXIT_CODES); nothing of UFL.

Every way a run ends is one line (on rank 0 only, under MPI) and an exit code. Output folders follow the rule of
fem_couette.output.folders. A closed standard output (``| head``) ends the printing quietly; the run goes on and
ends as it would have.
"""

from __future__ import annotations

import argparse
import atexit
import ctypes
import hashlib
import json
import os
import shlex
import signal
import sys
import threading
from pathlib import Path

from fem_couette._version import __version__
from fem_couette.analysis.quantities import text
from fem_couette.clock import process_age
from fem_couette.errors import ConvergenceError, SolverOptionError
from fem_couette.interrupts import checkpoint, handle_termination, signal_number, under_mpiexec
from fem_couette.model.scene import SceneError, derived_numbers, load_scene, replace
from fem_couette.output.folders import OUTPUTS, OutputFolder, OutputFolderError

EXIT_INTERNAL = 1  # a bug
EXIT_INPUT = 2  # a bad scene, key, value, option or file; a refused or busy output folder
EXIT_CONVERGENCE = 3  # Newton (or the pressure fixed point) failed; a spin-up not steady; failed sweep cases
EXIT_INTERRUPTED = 128 + signal.SIGINT  # 130: Ctrl-C (a sweep keeps its finished cases)
EXIT_TERMINATED = 128 + signal.SIGTERM  # 143: SIGTERM, handled as Ctrl-C is

EXIT_CODES = {
    0: "done",
    EXIT_INTERNAL: "internal error, a bug (the line names the exception; FEM_COUETTE_TRACEBACK=1 shows where)",
    EXIT_INPUT: "bad input: a scene value or key, a file, a PETSc option (unknown, or a bad value), an output "
                "folder refused or in use",
    EXIT_CONVERGENCE: "not converged: Newton failed, a spin-up not steady at spinup.end_time (its last state is "
                      "written, converged: false), sweep cases that failed",
    EXIT_INTERRUPTED: "Ctrl-C (SIGINT): stopped cleanly, nothing half-written",
    EXIT_TERMINATED: "SIGTERM: the same",
}
DESCRIPTION = """Finite elements for dense granular flow in split-bottom Couette cells (the local mu(I) rheology and the
non-local granular fluidity model).

  fem-couette solve demos/scenes/paper_transition.toml --out runs/transition
  fem-couette show SCENE             the resolved scene, every default filled in
  fem-couette COMMAND --help         the options of a command

Exit codes:
""" + "\n".join(f"  {code:<4} {meaning}" for code, meaning in EXIT_CODES.items())
SUFFIX = {"spinup": "_spinup", "converge": "_convergence", "sweep": "_sweep", "coulomb": "_coulomb"}


def _environment_rank() -> int:
    """This process's MPI rank, from the launcher's environment (MPICH/Hydra, Open MPI, PMIx), so that an
    error in reading the scene, before MPI is started, is printed once."""
    for name in ("PMI_RANK", "OMPI_COMM_WORLD_RANK", "PMIX_RANK"):
        if os.environ.get(name, "").isdigit():
            return int(os.environ[name])
    return 0


class _Console:
    """Standard output and error for rank 0 only; a closed pipe ends printing quietly, not the run."""

    def __init__(self):
        self.rank = _environment_rank()
        self.closed = False
        self.folder = None  # the output folder of the run, once open

    def say(self, message: str) -> None:
        if self.rank != 0 or self.closed:
            return
        try:
            print(message, flush=True)
        except BrokenPipeError:
            self._close_stdout()

    def _close_stdout(self) -> None:
        # Later writes (PETSc's monitors at the C level, Python's flush at exit) go to /dev/null instead of
        # failing again; Python would otherwise end with "Exception ignored ... BrokenPipeError" and code 120.
        self.closed = True
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)

    def error(self, message, code: int) -> int:
        if self.rank == 0:
            text = " ".join(str(message).splitlines())  # one line, whatever a key or a PETSc message held
            try:
                print(f"fem-couette: {text}", file=sys.stderr, flush=True)
            except (BrokenPipeError, OSError):
                pass
        return code

    def flush(self) -> None:
        try:
            sys.stdout.flush()
        except BrokenPipeError:
            self._close_stdout()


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


def _tolerances(items: list[str]) -> dict[str, float]:
    """--tolerance NAME=VALUE (repeatable) as solver.tolerances."""
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep:
            raise SceneError(f"--tolerance {item}: expected NAME=VALUE, e.g. --tolerance precession=1e-3")
    return out


def _scene(args):
    scene = load_scene(args.scene, args.set)
    if getattr(args, "tolerance", None):
        scene = replace(scene, **{"solver.tolerances": {**scene.solver.tolerances, **_tolerances(args.tolerance)}})
    if getattr(args, "petsc", None):
        scene.solver.petsc_options.update(petsc_options(args.petsc))
    return scene


class _Parser(argparse.ArgumentParser):
    """argparse with the one-line error of every other bad input (usage stays under --help)."""

    def error(self, message):
        self.exit(EXIT_INPUT, f"fem-couette: error: {' '.join(message.splitlines())} (see fem-couette --help)\n")


def _out_path(text: str) -> Path | str:
    return text if not text.strip() else Path(text)  # an empty path is refused by OutputFolder, with its name


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="fem-couette", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"fem-couette {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser, metavar="COMMAND",
                                title="commands")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("scene", type=Path, help="scene file (TOML)")
    common.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scene key, e.g. --set geometry.fill_height=0.12 (repeatable)")
    output = argparse.ArgumentParser(add_help=False)
    output.add_argument("--out", type=_out_path,
                        help="output folder (default runs/<scene name>[_<command>]-<hash of the resolved scene>); "
                             "refused if it is '.', a parent of it, home, '/' or holds files fem-couette did "
                             "not write, unless --force")
    output.add_argument("--force", action="store_true",
                        help="write into such a folder, and run what is far outside the cell's physics or the "
                             "machine; files fem-couette did not write are still never replaced")
    output.add_argument("--quiet", action="store_true", help="no progress lines")
    petsc = argparse.ArgumentParser(add_help=False)
    petsc.add_argument("--petsc", help='raw PETSc options, e.g. "-snes_monitor -snes_linesearch_type l2"')
    accuracy = argparse.ArgumentParser(add_help=False)
    accuracy.add_argument("--tolerance", action="append", default=[], metavar="NAME=ERROR",
                          help="refine until NAME's estimated error is at most ERROR, e.g. --tolerance "
                               "precession=1e-3 (repeatable; solver.tolerances; exit 3 past solver.max_cells or "
                               "solver.time_budget)")
    solve = sub.add_parser("solve", parents=[common, output, petsc, accuracy],
                           help="steady solve; writes DIR/solution.xdmf, results.json, omega.png")
    solve.add_argument("--initial", type=Path, metavar="DIR",
                       help="start Newton from the result in DIR (its omega.npz: a solve or a sweep case, any mesh)")
    sub.add_parser("spinup", parents=[common, output, petsc],
                   help="time-dependent solve from rest to the steady state (scene section [spinup]); "
                        "writes DIR/spinup.xdmf (time series), history.csv, solution.xdmf, results.json")
    conv = sub.add_parser("converge", parents=[common, output, petsc],
                          help="mesh-refinement (and regularisation) convergence study of the quantities of interest")
    conv.add_argument("--degrees", default="1,2", help="element degrees, e.g. 1,2,3 (default 1,2)")
    conv.add_argument("--levels", type=int, default=3, help="meshes per degree, h halving (default 3)")
    conv.add_argument("--regularisation", help="regularisation sizes on the finest mesh, e.g. 1e-2:1e-6 (decades)")
    conv.add_argument("--adaptive", type=int, nargs="?", const=4, default=0, metavar="STEPS",
                      help="also refine adaptively from the coarsest mesh, STEPS times (default 4)")
    sweep = sub.add_parser("sweep", parents=[common, output, petsc, accuracy],
                           help="vary scene keys over lists or ranges, each case warm-started from its neighbour; "
                                "resumable; writes DIR/sweep.{csv,json,xdmf} and DIR/cases/")
    sweep.add_argument("--vary", action="append", default=[], metavar="KEY=VALUES",
                       help="e.g. geometry.fill_height=0.39:0.84:0.01*R_s (a:b:step, b included; a,b,c; units *R_s, "
                            "*d); repeat for the Cartesian product, the warm-start chain runs along the last key")
    sweep.add_argument("--processes", type=int, default=1, metavar="N",
                       help="N chains in N processes (contiguous chunks of the cases; default 1)")
    sweep.add_argument("--cold", action="store_true", help="solve every case from rest")
    coul = sub.add_parser("coulomb", parents=[common, output],
                          help="rate-independent narrow-band model (Unger et al. 2004) for the scene's surface "
                               "pressure and outer radius: switch height, coexistence range; writes "
                               "DIR/coulomb.{json,csv,png}")
    coul.add_argument("--heights", default="0.1:1.5:0.01", metavar="VALUES",
                      help="H/R_s of the scan, a:b:step or a,b,c (default 0.1:1.5:0.01)")
    sub.add_parser("show", parents=[common], help="print the resolved scene and derived numbers")
    rep = sub.add_parser("reproduce", parents=[output],
                         help="every result of Jop, PRE 77, 032301 (2008): sweeps, figures, OUT/REPORT.md "
                              "(resumable: the sweeps are stored under OUT/sweeps; default OUT runs/reproduce, "
                              "runs/reproduce_quick with --quick; the committed paper/ only when named)")
    rep.add_argument("--quick", action="store_true", help="coarse P1 mesh, few cases, no error bars (CI, < 3 min)")
    rep.add_argument("--processes", type=int, default=2, help="sweep worker processes (default 2)")
    return parser


def default_folder(command: str, scene, **settings) -> Path:
    """runs/<scene name><suffix>-<8 hex digits of the resolved scene and the command's settings>: a default
    folder names what is in it, so that a --set never lands in the folder of the unmodified scene."""
    text = json.dumps({"command": command, "scene": scene.to_dict(), **settings}, sort_keys=True, default=str)
    return Path("runs") / f"{scene.name}{SUFFIX.get(command, '')}-{hashlib.sha256(text.encode()).hexdigest()[:8]}"


def main(argv: list[str] | None = None) -> int:
    """Run one command line (``argv``, default sys.argv); returns its exit code (EXIT_CODES)."""
    console = _Console()
    collective = under_mpiexec()
    handle_termination(collective)
    try:
        code = _main(argv, console)
        if collective:  # a signal that came after the last checkpoint (interrupts.py)
            from fem_couette._backend import MPI

            checkpoint(MPI.COMM_WORLD)
        return code
    except KeyboardInterrupt as err:
        signum = signal_number(err)
        stored = getattr(err, "stored", None) is not None  # a sweep's Interrupted says what it kept
        folder = console.folder
        if stored:
            detail = str(err).removeprefix("interrupted: ")
        elif folder is not None and folder.committed:
            detail = f"after its result was written, complete, to {folder.path}"
        else:
            detail = "stopped before its result was complete; the output folder holds what it held before"
        return console.error(f"error: {'interrupted' if signum == signal.SIGINT else 'terminated'}: {detail} "
                             f"({signal.Signals(signum).name})", 128 + signum)
    except (SceneError, SolverOptionError, OutputFolderError) as err:
        return console.error(f"error: {err}", EXIT_INPUT)
    except ConvergenceError as err:
        return console.error(f"error: {err}", EXIT_CONVERGENCE)
    except OSError as err:
        return console.error(f"error: {f'{err.strerror or err}: {err.filename or ""}'.rstrip(': ')}", EXIT_INPUT)
    except MemoryError:
        return console.error("error: out of memory (coarsen the mesh: mesh.size, mesh.band_size, or lower "
                             "solver.degree)", EXIT_INTERNAL)
    except Exception as err:
        if os.environ.get("FEM_COUETTE_TRACEBACK"):
            raise
        return console.error(f"internal error: {type(err).__name__}: {err} (a bug in fem-couette; "
                             "FEM_COUETTE_TRACEBACK=1 shows where)", EXIT_INTERNAL)
    finally:
        console.flush()


def _main(argv, console: _Console) -> int:
    parser = _parser()
    args, extra = parser.parse_known_args(argv)
    # PETSc users write options as they are: fem-couette solve SCENE -snes_monitor -snes_linesearch_type l2
    if extra and (args.command in ("show", "coulomb", "reproduce") or any(t.startswith("--") for t in extra)
                  or not extra[0].startswith("-")):
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    if extra:
        args.petsc = " ".join(filter(None, [getattr(args, "petsc", None), shlex.join(extra)]))

    def log(message):
        if not args.quiet:
            console.say(message)

    if args.command == "reproduce":
        return _reproduce(args, console, log)
    scene = _scene(args)
    if args.command == "show":
        console.say(json.dumps({"scene": scene.to_dict(), "derived": derived_numbers(scene)}, indent=2,
                               allow_nan=False))
        return 0
    if args.command == "coulomb":
        return _coulomb(args, scene, console, log)
    if args.command in ("solve", "spinup"):  # refused at once, before DOLFINx and PETSc are imported
        out = args.out if args.out is not None else default_folder(args.command, scene)
        OutputFolder(out, force=args.force, names=OUTPUTS[args.command]).check()
        _check_size(args, scene)
    painter = None
    if args.command == "solve" and not under_mpiexec():
        # matplotlib is imported and the picture drawn by a second process on the other core, while this one
        # imports DOLFINx and solves (output.painter); under mpiexec the ranks have the cores
        from fem_couette.output.painter import Painter

        painter = Painter()
    MPI = _heavy_imports()
    comm = MPI.COMM_WORLD
    if scene.solver.petsc_options:  # a misspelt option is refused by name before any work
        from fem_couette.solvers.newton import check_petsc_options

        check_petsc_options(scene.solver.petsc_options)
    if args.command == "sweep":
        return _sweep(args, scene, comm, console, log)
    if args.command == "converge":
        return _converge(args, scene, comm, console, log)
    if args.command == "spinup":
        from fem_couette.studies import spinup

        with OutputFolder(out, comm, force=args.force, names=OUTPUTS["spinup"]) as folder:
            console.folder = folder
            result = spinup.run(scene, folder, comm, log=log)
        q = result.solution.qoi
        log(f"{scene.name}: {'steady' if result.steady else 'NOT steady'} at t = {result.history[-1]['t']:.4g} s "
            f"after {result.accepted} steps ({result.rejected} rejected), {result.newton_iterations} Newton "
            f"iterations, {result.wall_time:.1f} s; omega_p = {text(q['precession'])} -> {folder.path}")
        if not result.steady:
            raise ConvergenceError(
                f"spin-up not steady at t = {result.history[-1]['t']:.4g} s (spinup.end_time "
                f"{scene.spinup.end_time:g} s, spinup.max_steps {scene.spinup.max_steps}): the last state is in "
                f"{folder.path} with converged: false; raise spinup.end_time or spinup.max_steps")
        return 0
    from fem_couette.output.files import picture_spec, write_solution
    from fem_couette.studies.error_bars import solve_with_error_bars

    initial = _initial(args.initial, comm) if args.initial is not None else None
    startup = comm.allreduce(process_age(), op=MPI.MAX)
    def solved(sol):
        painter.submit(picture_spec(sol))

    with OutputFolder(out, comm, force=args.force, names=OUTPUTS["solve"]) as folder:
        console.folder = folder
        sol = solve_with_error_bars(scene, comm, log=log, initial=initial, solved=solved if painter else None)
        sol.timings.startup = startup
        write_solution(sol, folder, painted=painter.newest if painter else None)  # the last mesh's is sol's
    elapsed = comm.allreduce(process_age(), op=MPI.MAX)
    q = sol.qoi
    band = q["surface_band"] or q["axis_band"]
    bars = sol.error_bars

    def value(name, number, spec):
        error = getattr(bars, name).error if bars is not None else None
        return text(number, spec) + ("" if error is None else f" +- {error:.1g}")

    centre, width = ("surface_centre", "surface_width") if q["surface_band"] else ("axis_centre", "axis_width")
    console.say(f"{scene.name}: {q['regime']}, omega_p = {value('precession', q['precession'], '.4f')}"
                + (f", band centre {value(centre, band['centre/R_s'], '.4f')} R_s, width "
                   f"{value(width, band['width/R_s'], '.4f')} R_s" if band else "")
                + f", torque {value('torque', q['torque']['reaction'], '.5g')} N m; {sol.dofs} dofs, "
                f"{sol.continuation.iterations} Newton iterations, {elapsed:.1f} s -> {folder.path}")
    return 0


def _initial(folder: Path, comm):
    """Omega of an earlier result (DIR/omega.npz of a solve or a sweep case), to start Newton from."""
    from fem_couette.output.files import load_field

    field = load_field(folder / "omega.npz", comm) if (folder / "omega.npz").is_file() else None
    if field is None:
        raise SceneError(f"--initial {folder}: no readable omega.npz there (the result folder of a solve or of a "
                         "sweep case)")
    return field


def _heavy_imports():
    """DOLFINx, PETSc, SciPy and Gmsh, imported with Ctrl-C and SIGTERM held until they are loaded (at most a
    second or two): an interrupt inside the import of an extension module can leave it half-initialised, and
    VTK's did segfault at exit (2 of 40 random signals into a solve, when the picture was drawn by pyvista).
    Returns mpi4py's MPI."""
    from fem_couette.interrupts import interrupt_deferred

    with interrupt_deferred():
        import gmsh  # noqa: F401

        from fem_couette._backend import MPI
        from fem_couette.solvers import steady  # noqa: F401
    return MPI


def _check_size(args, scene, what: str = "this run") -> None:
    from fem_couette.discretisation.sizing import refusal

    reason = None if args.force else refusal(scene, what)
    if reason:
        raise SceneError(reason)


def _reproduce(args, console: _Console, log) -> int:
    if args.processes < 1:
        raise SceneError(f"--processes {args.processes}: must be at least 1")
    out = args.out if args.out is not None else Path("runs") / ("reproduce_quick" if args.quick else "reproduce")
    OutputFolder(out, force=args.force, names=OUTPUTS["reproduce"]).check()
    MPI = _heavy_imports()
    from fem_couette.studies import reproduce

    with OutputFolder(out, MPI.COMM_WORLD, force=args.force, names=OUTPUTS["reproduce"]) as folder:
        console.folder = folder
        results = reproduce.run(folder, quick=args.quick, processes=args.processes, log=log)
    t = results["transition"]["0.16"]
    fine = t[max(k for k in t if k.startswith("L"))]
    console.say(f"transition at 0.16 rad/s: omega_p = 0.5 at H/R_s = {fine['centre']}, width {fine['width']}; "
                f"-> {folder.path / 'REPORT.md'}")
    return 0


def _converge(args, scene, comm, console: _Console, log) -> int:
    from fem_couette.studies import convergence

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
    from fem_couette.model.scene import replace

    finest = convergence.refined(replace(scene, **{"solver.degree": max(degrees)}), args.levels - 1)
    _check_size(args, finest, f"the finest solve (P{max(degrees)}, level {args.levels - 1})")
    out = args.out if args.out is not None else default_folder("converge", scene, degrees=degrees, levels=args.levels,
                                     regularisation=regularisations, adaptive=args.adaptive)
    with OutputFolder(out, comm, force=args.force, names=OUTPUTS["converge"]) as folder:
        console.folder = folder
        study = convergence.run(scene, degrees, args.levels, regularisations, comm, log=log,
                                adaptive_steps=args.adaptive)
        convergence.write(study, folder, comm)
    for line in convergence_summary(study, degrees[-1]):
        log(line)
    log(f"-> {folder.path}")
    return 0


def convergence_summary(study, degree: int) -> list[str]:
    """One line per quantity that the finest solve has: its value, the error estimate ("no estimate" where
    there is none) and where it comes from."""
    lines = []
    for name, ref in study.reference.items():
        if ref["value"] is None:
            lines.append(f"{name}: not found on the finest mesh")
            continue
        order = study.richardson[degree][name]["order"]
        error = f"+- {ref['error']:.2g}" if ref["error"] is not None else "(no estimate)"
        lines.append(f"{name}: {ref['value']:.6g} {error} ({ref['source']}"
                     + (f", observed order {order:.2f})" if order else ")"))
    return lines


def _sweep(args, scene, comm, console: _Console, log) -> int:
    from fem_couette.studies import sweep

    vary = [sweep.parse_vary(text, scene) for text in args.vary]
    cases = sweep.plan(scene, vary, not args.cold, args.processes)  # every case valid, before any work
    for case in cases:
        _check_size(args, case.scene, f"sweep case {case.index}")
    out = args.out if args.out is not None else default_folder("sweep", scene, vary=vary)
    with OutputFolder(out, comm, force=args.force, names=OUTPUTS["sweep"]) as folder:
        console.folder = folder
        rows = sweep.run(scene, vary, folder, processes=args.processes, warm=not args.cold, comm=comm, log=log)
    failed = [row for row in rows if not row["converged"]]
    iterations = sum(row["newton_iterations"] or 0 for row in rows)
    console.say(f"{scene.name}: {len(rows)} cases, {len(rows) - len(failed)} converged, {iterations} Newton "
                f"iterations, {sum(row['wall_s'] or 0 for row in rows):.1f} s of solves -> {folder.path}/sweep.csv, "
                "sweep.json, sweep.xdmf")
    if failed:
        first = failed[0]
        values = ", ".join(f"{k}={v}" for k, v in first["values"].items())
        raise ConvergenceError(f"{len(failed)} of {len(cases)} cases did not converge (first: case {first['index']}, "
                               f"{values}: {(first['diagnosis'] or '')[:300]}); see {folder.path / 'sweep.csv'}")
    return 0


def _coulomb(args, scene, console: _Console, log) -> int:
    MPI = _heavy_imports()
    from fem_couette.studies import coulomb_limit as companion
    from fem_couette.studies import sweep

    comm = MPI.COMM_WORLD
    heights = sweep.parse_values(args.heights, f"--heights {args.heights}")
    if any(not h > 0 for h in heights):
        raise SceneError(f"--heights {args.heights}: H/R_s must be positive")
    out = args.out if args.out is not None else default_folder("coulomb", scene, heights=heights)
    with OutputFolder(out, comm, force=args.force, names=OUTPUTS["coulomb"]) as folder:
        console.folder = folder
        study = companion.coulomb_study(scene, heights, folder, comm, log=log)
    low_high = study["coexistence"]
    switch = study["switch_height"]
    # the answer, printed even with --quiet
    console.say(f"{scene.name}: switch height H/R_s = {switch:.6f}" if switch is not None else
                f"{scene.name}: no switch height ({study['note']})")
    console.say(f"coexistence of open and closed minima: {low_high['low']:.6f} < H/R_s < {low_high['high']:.6f}"
                if low_high and low_high["low"] < low_high["high"] else f"no coexistence range ({study['note']})")
    console.say(f"scene H/R_s = {study['height_ratio']:.4f}: the {study['selected']} band is selected "
                f"(p_surface / (phi rho_s g R_s) = {study['surface_pressure']:.4g}, R_o/R_s = "
                f"{study['outer_radius']:.4g}) -> {folder.path}/coulomb.json, coulomb.csv, coulomb.png")
    return 0


def run() -> None:
    """The console script: main(), then exit with its code.

    Once main() has returned, every file is written and closed and the one line printed; the exit handlers
    (PETSc's and MPI's finalisation) run, C's stdio is flushed, and the process ends without the
    interpreter's teardown of its modules and objects, which took 0.4-0.5 s of a 5 s solve (and freed nothing
    that the operating system does not free). Where another thread still runs, the ordinary exit waits for it.
    """
    code = main()
    # Whatever arrives while the interpreter and PETSc shut down must not print a traceback over the one line.
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_IGN)
    if threading.active_count() > 1:
        sys.exit(code)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (| head): nothing more is printed anyway
            pass
    atexit._run_exitfuncs()
    # os._exit does not flush C's stdio, through which PETSc prints (its monitors, into a file or a pipe)
    ctypes.CDLL(None).fflush(None)
    os._exit(code)


if __name__ == "__main__":
    run()
