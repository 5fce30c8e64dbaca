"""Geometry core: small pure functions on tensors (conventions: :mod:`geoadapt.conventions`)."""
