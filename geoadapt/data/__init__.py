"""Data: synthetic generators, the real data sets' loaders and frame-pair sampling."""
