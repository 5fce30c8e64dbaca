"""The recipe builders' former place: they live in :mod:`geoadapt.recipe.build` (and the parameter groups in
:mod:`geoadapt.train.parameters`); the names are re-exported here."""

from ..recipe.build import (build_dataset, build_objective, check_component_options, check_components,  # noqa: F401
                            check_input_size)
from .parameters import ParameterReport, parameter_report, phase_parameters  # noqa: F401

__all__ = ["check_component_options", "check_components", "check_input_size", "build_objective", "build_dataset",
           "ParameterReport", "parameter_report", "phase_parameters"]
