"""Shared test setup: any pygame window opened by a test is headless, and the slow tests are
marked."""

import os
from pathlib import Path

import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


#: Tests of more than about 2.5 s each on two cores (`pytest --durations`), marked slow so that
#: `make fast` (`pytest -m "not slow"`) leaves them out: training, whole comparisons, the
#: report's figures, the accuracy references, subprocess probes. Names without parameters.
SLOW = {
    "test_comparison.py::test_smoke_train_every_algorithm_then_compare",
    "test_comparison.py::test_compare_pools_members_and_writes_tables",
    "test_actor_export.py::test_shipped_evaluations_are_unchanged",
    "test_actor_export.py::test_actor_equals_sb3_predict",
    "test_reproduce.py::*",
    "test_bench.py::test_quick_benchmark_prints_every_row_with_finite_positive_numbers",
    "test_conventions.py::test_the_module_qualified_id_works_in_spawned_workers",
    "test_evaluation.py::test_a_filtering_policy_shared_by_two_threads_gives_each_the_solo_result",
    "test_evaluation.py::test_results_are_deterministic_for_a_seed",
    "test_evaluation.py::test_cost_matches_the_native_rollout",
    "test_evaluation.py::test_cli",
    "test_accuracy.py::test_rk4_with_default_substeps_matches_dop853",
    "test_package.py::test_bare_command_is_the_comparison_and_needs_neither_sb3_nor_torch",
    "test_package.py::test_a_missing_optional_dependency_gives_one_line_with_the_install_hint",
    "test_model_trust.py::test_default_paths_never_unpickle",
    "test_model_trust.py::test_the_default_comparison_ignores_local_folders_of_shipped_names",
    "test_model_trust.py::test_loading_and_evaluating_shipped_models_needs_no_torch_and_no_pickle",
    "test_limits.py::test_a_forked_child_steps_what_it_inherited",
    "test_limits.py::test_huge_sizes_raise_a_named_value_error_instead_of_aborting",
    "test_cli_outputs.py::test_compare_leaves_nothing_stale",
    "test_cli_outputs.py::test_compare_nan_actions_are_one_line",
    "test_sb3.py::test_ppo_learns_without_error",
    "test_readme.py::test_block_runs_as_pasted",
    "test_release.py::test_the_wheel_installs_and_runs_without_rust_and_the_sdist_builds",
    "test_realism.py::test_each_sweep_starts_where_the_references_hold_and_ends_where_they_break",
    "test_realism.py::test_largest_latency_is_the_survival_boundary",
    "test_realism.py::test_lowest_supply_voltage_is_the_survival_boundary",
    "test_realism.py::test_coarsest_encoder_is_the_last_rung_of_an_unbroken_run",
    "test_realism.py::test_widest_backlash_is_the_largest_accepted_for_lqr_and_none_for_a_falling_policy",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        name = f"{Path(str(item.fspath)).name}::{item.originalname}"
        if name in SLOW or f"{Path(str(item.fspath)).name}::*" in SLOW:
            item.add_marker(pytest.mark.slow)
