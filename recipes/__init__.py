"""Shipped recipes (YAML). Load them with :func:`geoadapt.load_recipe` by name, e.g. ``"colonadapter"``."""
