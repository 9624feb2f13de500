"""The errors a run can end with, importable without PETSc (the command line maps each to an exit code)."""


class ConvergenceError(RuntimeError):
    """Newton failed for good, or a run did not reach what it promised (a spin-up that is not steady); the
    message carries the stage, the reason and the residual history."""


class SolverOptionError(ValueError):
    """PETSc refused a solver option: unknown, unused, or a bad value."""
