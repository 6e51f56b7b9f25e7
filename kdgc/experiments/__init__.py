"""Experiments: the paper's wall runs, the validation runs, their metrics and figures."""

from kdgc.experiments.metrics import check_acceptance, compute_metrics, format_table
from kdgc.experiments.paper import ACCEPTANCE, paper_setup, paper_wall
from kdgc.experiments.plots import plot_run
from kdgc.experiments.validation import (
           other_arm_table,
           panda_sphere,
           panda_table,
           planar_arc,
           table_experiment,
)

__all__ = ["ACCEPTANCE", "check_acceptance", "compute_metrics", "format_table",
           "other_arm_table", "panda_sphere", "panda_table", "paper_setup", "paper_wall",
           "planar_arc", "plot_run", "table_experiment"]
