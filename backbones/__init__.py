"""Backbone families, one sub-package each. Importing this package registers every built-in preset."""

from . import vggt  # noqa: E402,F401
