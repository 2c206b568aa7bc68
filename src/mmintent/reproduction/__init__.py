"""Reproducing the paper's Tables 3 and 4: the runs of a sweep, running them, the report."""
