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
    KeyboardInterrupt raised inside a PETSc callback reaches Python as a PETSc error: 19 of 40 Ctrl-C's timed
    at random inside coarse solves became a "failed" Newton solve, and the continuation went on. The block
    gets the list of interrupts received so far (empty until Ctrl-C), so that a long step can stop early.
    """
    received = []
    if threading.current_thread() is not threading.main_thread():
        yield received
        return
    previous = signal.signal(signal.SIGINT, lambda signum, frame: received.append(frame))
    try:
        yield received
    finally:
        signal.signal(signal.SIGINT, previous)
        if received and callable(previous):
            previous(signal.SIGINT, received[0])
