"""Learned balancers against the linear references, on the same scenarios and seeds.

::

    from krang_env.studies.comparison import compare, learned_controllers, reference_controllers

    result = compare(reference_controllers() + learned_controllers(["ppo", "sac", "td3"]))
    print(result.to_markdown())
    result.write("comparison")          # comparison.md, summary.csv, runs.csv, robustness.csv

``krang-env compare`` runs the same from the command line, with plots
(:mod:`krang_env.studies.comparison.plots`, needs matplotlib).
"""

from krang_env.studies.comparison.robustness import (
    Trajectory,
    largest_kick,
    largest_noise,
    largest_tilt,
    survives,
    trajectory,
)
from krang_env.studies.comparison.runner import (
    Comparison,
    Controller,
    Run,
    compare,
    learned_controllers,
    reference_controllers,
)
from krang_env.studies.comparison.stats import (
    Estimate,
    Profile,
    bootstrap_ci,
    estimate,
    iqm,
    performance_profile,
    probability_of_improvement,
    stratified_estimate,
)
from krang_env.studies.comparison.suite import GROUPS, REALISM_GROUPS, SUITES, suite

__all__ = [
    "GROUPS",
    "REALISM_GROUPS",
    "SUITES",
    "Comparison",
    "Controller",
    "Estimate",
    "Profile",
    "Run",
    "Trajectory",
    "bootstrap_ci",
    "compare",
    "estimate",
    "iqm",
    "largest_kick",
    "largest_noise",
    "largest_tilt",
    "learned_controllers",
    "performance_profile",
    "probability_of_improvement",
    "reference_controllers",
    "stratified_estimate",
    "suite",
    "survives",
    "trajectory",
]
