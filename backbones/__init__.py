"""Backbone families, one sub-package each. Importing this package registers every built-in preset."""
