"""The ``fem-couette`` console script: Ctrl-C and SIGTERM are handled before anything else is imported, so
that even a signal during start-up ends with one line and its exit code."""

from __future__ import annotations

import signal
import sys


def run() -> None:
    """The console script: signals handled first, then fem_couette.cli.run."""
    import fem_couette.clock  # noqa: F401  (its fallback clock starts here)
    from fem_couette.interrupts import handle_termination, signal_number, under_mpiexec

    handle_termination(collective=under_mpiexec())
    try:
        from fem_couette.cli import run as cli_run
    except KeyboardInterrupt as err:
        signum = signal_number(err)
        print(f"fem-couette: error: {'interrupted' if signum == signal.SIGINT else 'terminated'}: while starting, "
              f"nothing was done ({signal.Signals(signum).name})", file=sys.stderr)
        sys.exit(128 + signum)
    cli_run()
