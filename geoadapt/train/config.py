"""The recipe schema's former place: it lives in :mod:`geoadapt.recipe.schema`; the names are re-exported here."""

from ..recipe.schema import *  # noqa: F401,F403
from ..recipe.schema import __all__  # noqa: F401
