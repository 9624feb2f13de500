"""fem-couette: finite elements for dense granular flow in the split-bottom Couette cell (local mu(I)).

    import fem_couette
    scene = fem_couette.load_scene("demos/scenes/paper_open.toml", {"geometry.fill_height": 0.045})
    sol = fem_couette.solve(scene)
    sol.quantities.precession, sol.quantities.surface_centre
    fem_couette.write(sol, "runs/open")

``import fem_couette`` is cheap: everything is loaded when first used (the command line installs its signal
handlers before anything heavy is imported). ``fem_couette.sweep``, ``fem_couette.convergence`` and
``fem_couette.reproduce`` are the studies' modules.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fem_couette._version import __version__

if TYPE_CHECKING:
    from fem_couette.analysis.quantities import Quantities
    from fem_couette.errors import ConvergenceError
    from fem_couette.model.scene import Scene, SceneError, load_scene
    from fem_couette.solvers.steady import Solution
    from fem_couette.solvers.transient import SpinupResult

__all__ = ["ConvergenceError", "Quantities", "Scene", "SceneError", "Solution", "__version__", "error_bars",
           "load_scene", "solve", "solve_to_tolerance", "spinup", "write"]

_LAZY = {  # attribute -> module that defines it (an attribute of that name) or is it (the module itself)
    "Scene": "fem_couette.model.scene", "SceneError": "fem_couette.model.scene", "load_scene": "fem_couette.model.scene",
    "ConvergenceError": "fem_couette.errors", "Quantities": "fem_couette.analysis.quantities",
    "Solution": "fem_couette.solvers.steady",
}
_MODULES = {"sweep": "fem_couette.studies.sweep", "convergence": "fem_couette.studies.convergence",
            "reproduce": "fem_couette.studies.reproduce"}


def solve(scene: Scene, comm: Any = None, log=None, initial=None, section=None) -> Solution:
    """The steady state of ``scene`` (fem_couette.solvers.steady.solve); raises ConvergenceError rather than
    return an unconverged field.

    ``comm``: the MPI communicator (default MPI.COMM_WORLD); ``log``: called with one line per continuation
    stage; ``initial``: a converged Omega (a dolfinx Function) of a neighbouring problem to start Newton from,
    on any mesh of the section (stretched if H or R_o differ); ``section``: a prebuilt mesh (adaptivity).
    """
    from fem_couette._backend import MPI
    from fem_couette.solvers import steady

    return steady.solve(scene, comm or MPI.COMM_WORLD, log=log, initial=initial, section=section)


def error_bars(solution: Solution, comm: Any = None) -> Solution:
    """``solution`` with ``solution.error_bars`` set: each quantity's ``value``, ``error`` and its parts
    (fem_couette.studies.error_bars; the command line and sweeps attach them to every solve)."""
    from fem_couette.studies import error_bars as bars

    return bars.attach(solution, comm)


def solve_to_tolerance(scene: Scene, tolerances: dict[str, float], comm: Any = None, log=None) -> Solution:
    """Solve, and refine the mesh until each named quantity's estimated error is within its tolerance, e.g.
    ``{"precession": 1e-3}`` (fem_couette.studies.error_bars.solve_to_tolerance; raises ToleranceError, a
    ConvergenceError, past solver.max_cells or solver.time_budget)."""
    from fem_couette.studies import error_bars as bars

    return bars.solve_to_tolerance(scene, tolerances, comm, log=log)


def write(solution: Solution, directory: str | Path, force: bool = False) -> Path:
    """DIR/solution.xdmf (+ .h5), results.json, omega.png and omega.npz of a solution, under the rule of
    fem_couette.output.folders (a folder of someone else's files is refused unless ``force``; no file of
    theirs is ever replaced). Returns the folder."""
    from fem_couette.output.files import write_solution

    return write_solution(solution, directory, force=force)


def spinup(scene: Scene, comm: Any = None, log=None) -> SpinupResult:
    """The time-dependent solve from rest to the steady state (fem_couette.solvers.transient.spinup): its
    ``solution``, ``history`` (one row per accepted step) and ``steady``."""
    from fem_couette._backend import MPI
    from fem_couette.solvers import transient

    return transient.spinup(scene, comm or MPI.COMM_WORLD, log)


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    if name in _MODULES:
        return importlib.import_module(_MODULES[name])
    raise AttributeError(f"module 'fem_couette' has no attribute {name!r}")
