"""Errors that medusa-sim raises on bad input or a failed run (defined in :mod:`controllers.errors`,
the bottom layer, so that the laws and the simulator raise the same types)."""

from controllers.errors import ConfigError, DivergenceError, MedusaSimError, require_finite

__all__ = ["ConfigError", "DivergenceError", "MedusaSimError", "require_finite"]
