"""Errors that medusa-sim raises on bad input or a failed run (defined in :mod:`controllers.errors`,
the bottom layer, so that the laws and the simulator raise the same types), and the SIGTERM
interruption of an output folder being built."""

from controllers.errors import ConfigError, DivergenceError, MedusaSimError, require_finite


class RenderError(MedusaSimError, RuntimeError):
    """A video could not be drawn (a drawing process died; :mod:`medusa_sim.output.video`)."""


class ResourceError(MedusaSimError, RuntimeError):
    """A file medusa-sim ships (the vehicle model, an example) is missing or unreadable: the
    installation is broken (:mod:`medusa_sim.resources`); the message names the file."""


class Interrupted(BaseException):
    """SIGTERM while an output folder was being built (raised from the signal handler of
    :func:`medusa_sim.output.outputs.staged_folder`, so that every ``finally`` on the way out runs
    and the staging folder is removed). A BaseException, as KeyboardInterrupt: no ``except
    Exception`` swallows it."""


__all__ = ["ConfigError", "DivergenceError", "Interrupted", "MedusaSimError", "RenderError", "ResourceError",
           "require_finite"]
