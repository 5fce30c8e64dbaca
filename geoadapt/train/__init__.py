"""Training: the :class:`Trainer`, each phase's parameters (:mod:`.parameters`) and checkpoints
(:mod:`.checkpoint`); the recipe and what it builds are :mod:`geoadapt.recipe`'s.

Example:
    >>> import geoadapt
    >>> from geoadapt.train import Trainer
    >>> recipe = geoadapt.load_recipe("colonadapter_tiny", ["train.steps=20"])
    >>> recipe.train.steps, recipe.backbone.name
    (20, 'dust3r_tiny')
    >>> Trainer(recipe, out_dir="runs/tiny").fit()   # doctest: +SKIP
"""

from ..recipe.schema import RecipeConfig, RecipeError

__all__ = ["RecipeConfig", "RecipeError", "Trainer"]


def __getattr__(name: str):
    # The trainer pulls in tqdm and TensorBoard; load it only when asked for.
    if name == "Trainer":
        from .trainer import Trainer

        return Trainer
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
