from fem_couette.entry import run

run()
