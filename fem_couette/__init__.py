"""fem-couette: finite elements for dense granular flow in the split-bottom Couette cell (local mu(I)).

``import fem_couette`` is cheap: the scene and the solver are loaded when first used (the command line
installs its signal handlers before anything heavy is imported)."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from fem_couette.errors import ConvergenceError
    from fem_couette.model.scene import Scene, SceneError, load_scene

__version__ = "0.1.0"
__all__ = ["ConvergenceError", "Scene", "SceneError", "load_scene", "solve"]


def solve(scene, comm=None, log=None, initial=None, section=None):
    """Steady solve of a Scene (``initial``: a neighbouring solution's Omega to start from); see
    :func:`fem_couette.solvers.steady.solve`."""
    from fem_couette._backend import MPI
    from fem_couette.solvers import steady

    return steady.solve(scene, comm or MPI.COMM_WORLD, log=log, initial=initial, section=section)


def __getattr__(name: str):
    if name in ("Scene", "SceneError", "load_scene"):
        from fem_couette.model import scene

        return getattr(scene, name)
    if name == "ConvergenceError":
        from fem_couette.errors import ConvergenceError

        return ConvergenceError
    raise AttributeError(f"module 'fem_couette' has no attribute {name!r}")
