"""Recipes, from a YAML file to the model, objective and data set it describes: the one path every command takes.

- :mod:`.schema`: the config dataclasses (:class:`RecipeConfig` & co) and the strict parser;
- :mod:`.loading`: finding recipe files, ``base:`` inheritance, ``${VARIABLE}`` references (:func:`load_recipe`);
- :mod:`.overrides`: ``key.sub=value`` command-line overrides;
- :mod:`.build`: :func:`build_model`, :func:`build_objective`, :func:`build_dataset`, :func:`check_components`.
"""

from .build import (build_backbone, build_dataset, build_model, build_objective, check_component_options,
                    check_components, check_input_size)
from .loading import find_recipe, list_recipes, load_recipe, read_recipe_yaml, recipe_dir, resolve_env
from .overrides import apply_overrides
from .schema import (AdapterConfig, BackboneConfig, DataConfig, EvalConfig, ObjectiveConfig, RecipeConfig,
                     RecipeError, ScheduleConfig, StageConfig, TrainConfig, parse_recipe)

__all__ = ["RecipeConfig", "RecipeError", "BackboneConfig", "AdapterConfig", "ObjectiveConfig", "DataConfig",
           "ScheduleConfig", "StageConfig", "TrainConfig", "EvalConfig", "parse_recipe", "recipe_dir",
           "list_recipes", "find_recipe", "read_recipe_yaml", "load_recipe", "resolve_env", "apply_overrides",
           "build_model", "build_backbone", "build_objective", "build_dataset", "check_components",
           "check_component_options", "check_input_size"]
