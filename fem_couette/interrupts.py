"""Ctrl-C and SIGTERM: one exception for both, and held back over steps that must not be split.

A run ends on SIGINT (Ctrl-C) with KeyboardInterrupt and on SIGTERM with :class:`Terminated`, a
KeyboardInterrupt too, so that every clean-up path (a staging folder removed, a sweep's workers stopped, a
Newton solve stopped at its next convergence test) is the same for both; the command line turns them into
exit codes 130 and 143.

Under MPI an exception raised wherever the signal happens to land would leave the ranks at different places,
one unwinding while another waits in a collective for ever (seen: mpiexec -n 2 hung at 100 % CPU after one
Ctrl-C, rank 0 in a JIT broadcast, rank 1 in the output folder's barrier). mpiexec (Hydra) passes SIGINT and
SIGTERM on to every rank; with ``handle_signals(collective=True)`` a signal is only recorded, and
:func:`checkpoint` raises it on every rank at once, at points that all ranks pass together: every Newton
convergence test, each staging and commit of an output folder, and between the cases of a sweep.
"""

from __future__ import annotations

import os
import signal
import threading
from contextlib import contextmanager

HELD = (signal.SIGINT, signal.SIGTERM)


class Terminated(KeyboardInterrupt):
    """SIGTERM received (``kill PID``, a batch system's time limit): raised where Ctrl-C would raise."""

    signum = signal.SIGTERM


_pending: list[int] = []  # signals recorded in collective mode, not yet raised
_collective = False


def _raise_terminated(signum, frame):
    raise Terminated()


def _record(signum, frame):
    _pending.append(signum)


def handle_termination(collective: bool = False) -> None:
    """SIGTERM raises :class:`Terminated` (main thread; a SIGTERM that is ignored stays ignored). With
    ``collective`` (a run under mpiexec), SIGINT and SIGTERM are only recorded, for :func:`checkpoint`."""
    global _collective
    if threading.current_thread() is not threading.main_thread():
        return
    _collective = collective
    for s in HELD if collective else (signal.SIGTERM,):
        if signal.getsignal(s) is not signal.SIG_IGN:
            signal.signal(s, _record if collective else _raise_terminated)


def under_mpiexec() -> bool:
    """Whether this process is one of several MPI ranks, read from the launcher's environment (MPICH/Hydra,
    Open MPI, PMIx) so that it is known before MPI is imported."""
    return any(os.environ.get(name, "1").isdigit() and int(os.environ[name]) > 1
               for name in ("PMI_SIZE", "OMPI_COMM_WORLD_SIZE", "PMIX_SIZE") if name in os.environ)


def _raise(signum: int) -> None:
    raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


def pending() -> bool:
    """Whether a signal was recorded and not yet raised (collective mode)."""
    return bool(_pending)


def checkpoint(comm=None) -> None:
    """Raise a recorded signal, on every rank of ``comm`` at once (collective: call it where all ranks do).
    Nothing to do outside collective mode: there the handlers raise by themselves."""
    if not _collective:
        return
    signum = max(_pending, default=0)
    if comm is not None and comm.size > 1:
        signum = max(comm.allgather(signum))
    if signum:
        _pending.clear()
        _raise(signum)


def signal_number(err: KeyboardInterrupt) -> int:
    """The signal behind an interrupt: SIGTERM for Terminated, else SIGINT."""
    return getattr(err, "signum", signal.SIGINT)


@contextmanager
def interrupt_deferred():
    """Ctrl-C and SIGTERM inside the block are delivered when the block ends (main thread only; elsewhere a
    no-op). Only signals that Python handles are held: an ignored or default SIGTERM stays as it is.

    Used where an interrupt would leave a half-done state: inside dolfinx's NonlinearProblem constructor (a
    half-built one raises in __del__ at exit, a traceback after the one-line error), while a result is moved
    into its folder (fem_couette.folders), between storing a sweep case and reporting it, and around a Newton
    solve, where a KeyboardInterrupt raised inside a PETSc callback reaches Python as a PETSc error, a
    "failed" Newton solve that the continuation recovers from: of 40 Ctrl-C's timed at random inside coarse
    solves, 15 were lost (the solve finished) and 1 ended as a ConvergenceError; now all 40 interrupt. The
    block gets the list of signals received so far (empty until one comes), so that a long step can stop
    early.
    """
    received: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield received
        return
    # Not where a signal is ignored (a background job ignores SIGINT) or handled outside Python: there
    # nothing is held back, and nothing may be turned into an interrupt.
    previous = {s: signal.getsignal(s) for s in HELD}
    held = [s for s, handler in previous.items() if callable(handler)]
    for s in held:
        signal.signal(s, lambda signum, frame: received.append(signum))
    try:
        yield received
    finally:
        for s in held:
            signal.signal(s, previous[s])
        for s in dict.fromkeys(received):
            signal.raise_signal(s)  # to the handler that was there (KeyboardInterrupt for SIGINT)
