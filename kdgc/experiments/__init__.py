"""Experiments: the paper's wall runs, their metrics and figures."""

from .metrics import check_acceptance, compute_metrics, format_table
from .paper import ACCEPTANCE, paper_wall
from .plots import plot_run

__all__ = ["ACCEPTANCE", "check_acceptance", "compute_metrics", "format_table", "paper_wall",
           "plot_run"]
