"""``python -m fem_couette``: the command line."""

from fem_couette.entry import run

run()
