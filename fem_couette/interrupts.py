"""Ctrl-C held back over a few steps that must not be split."""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager


@contextmanager
def interrupt_deferred():
    """Ctrl-C inside the block is delivered when the block ends (main thread only; elsewhere a no-op).

    Used where an interrupt would leave a half-done state: inside dolfinx's NonlinearProblem constructor (a
    half-built one raises in __del__ at exit, a traceback after the one-line error), between storing a sweep
    case and reporting it (a stored case without its progress line), and around a Newton solve, where a
    KeyboardInterrupt raised inside a PETSc callback reaches Python as a PETSc error, a "failed" Newton solve
    that the continuation recovers from: of 40 Ctrl-C's timed at random inside coarse solves, 15 were lost (the
    solve finished) and 1 ended as a ConvergenceError; now all 40 interrupt. The block gets the list of
    interrupts received so far (empty until Ctrl-C), so that a long step can stop early.
    """
    received = []
    previous = signal.getsignal(signal.SIGINT)
    # Not in a thread (no signals there), and not where SIGINT is ignored (a background job) or handled
    # outside Python: there nothing is held back, and nothing may be turned into an interrupt.
    if threading.current_thread() is not threading.main_thread() or previous in (signal.SIG_IGN, None):
        yield received
        return
    signal.signal(signal.SIGINT, lambda signum, frame: received.append(frame))
    try:
        yield received
    finally:
        signal.signal(signal.SIGINT, previous)
        if received:
            signal.raise_signal(signal.SIGINT)  # to the handler that was there (KeyboardInterrupt by default)
