"""fem-couette: finite elements for dense granular flow in the split-bottom Couette cell (local mu(I))."""

from .scene import Scene, SceneError, load_scene
from .errors import ConvergenceError


def solve(scene, comm=None, log=None, initial=None, section=None):
    """Steady solve of a Scene (``initial``: a neighbouring solution's Omega to start from); see
    :func:`fem_couette.steady.solve`."""
    from . import steady
    from ._backend import MPI

    return steady.solve(scene, comm or MPI.COMM_WORLD, log=log, initial=initial, section=section)


__all__ = ["ConvergenceError", "Scene", "SceneError", "load_scene", "solve"]
__version__ = "0.1.0"
