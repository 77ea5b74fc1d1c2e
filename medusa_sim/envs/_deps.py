"""The ``envs`` extra, checked and imported: Gymnasium and PettingZoo, or an ImportError that
names the extra. PettingZoo sets SDL's audio variables in ``os.environ`` when imported; they are
put back, so that importing medusa_sim.envs changes nothing of the process's environment."""

from __future__ import annotations

import os

_environment = dict(os.environ)
try:
    import gymnasium
    import pettingzoo  # noqa: F401
except ImportError as exc:  # pragma: no cover - the extra is installed in CI
    raise ImportError(f"medusa_sim.envs needs Gymnasium and PettingZoo ({exc.name} is missing): "
                      "pip install medusa-sim[envs]") from exc
finally:
    for _name in set(os.environ) - set(_environment):
        del os.environ[_name]
    os.environ.update(_environment)

__all__ = ["gymnasium"]
