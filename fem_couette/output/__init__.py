"""Writing results: the rule for output folders, the files of a solution, plots and figures."""
