"""Run data from bags or reference runs, metrics, plots, the paper report."""
