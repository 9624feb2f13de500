"""Ctrl-C and SIGTERM: one exception for both, and held back over steps that must not be split.

A run ends on SIGINT (Ctrl-C) with KeyboardInterrupt and on SIGTERM with :class:`Terminated`, a
KeyboardInterrupt too, so that every clean-up path (a staging folder removed, a sweep's workers stopped, a
Newton solve stopped at its next convergence test) is the same for both; the command line turns them into
exit codes 130 and 143.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

HELD = (signal.SIGINT, signal.SIGTERM)


class Terminated(KeyboardInterrupt):
    """SIGTERM received (``kill PID``, a batch system's time limit): raised where Ctrl-C would raise."""

    signum = signal.SIGTERM


def _raise_terminated(signum, frame):
    raise Terminated()


def handle_termination() -> None:
    """SIGTERM raises :class:`Terminated` (main thread; a SIGTERM that is ignored stays ignored)."""
    if threading.current_thread() is threading.main_thread() and \
            signal.getsignal(signal.SIGTERM) is not signal.SIG_IGN:
        signal.signal(signal.SIGTERM, _raise_terminated)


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
