"""capsim: multidimensional capacitive sensing for robot-assisted dressing and bathing, simulated.

Importing capsim registers its gymnasium environments (`capsim/Dressing-v0`,
`capsim/Bathing-v0`, defined in `capsim.loop.envs`) without importing gymnasium or the simulator:
at once if gymnasium is already imported, else as soon as it is. The same registration is the
`gymnasium.envs` entry point in pyproject.toml, for the gymnasium versions that load plugins.

The library reports through `logging` under the "capsim" logger (e.g. a force stop, as a
warning from `capsim.world.control`) and prints nothing: the logger has a `NullHandler`, so its
records reach the terminal only where the application configures logging
(`logging.basicConfig()`, or a handler on "capsim").

The public API is re-exported lazily (PEP 562), so `import capsim` stays light:

==================== =============================== ============================================
`capacitance_matrix` `capsim.sensing.electrostatics` Maxwell matrix of conductors (trimesh), farads
`Sensor`             `capsim.sensing.sensor`         the paper's sensor: electrodes, capacitance
`load_dataset`       `capsim.learning.dataset.load`  a collected dataset: windows, labels, meta
==================== =============================== ============================================
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import logging
import sys

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())

_PUBLIC = {
    "capacitance_matrix": ("capsim.sensing.electrostatics", "capacitance_matrix"),
    "Sensor": ("capsim.sensing.sensor", "Sensor"),
    "load_dataset": ("capsim.learning.dataset", "load"),
}
__all__ = ["ENVIRONMENTS", "Sensor", "capacitance_matrix", "load_dataset", "register_envs"]


def __getattr__(name: str):
    """The public API, imported on first use."""
    if name not in _PUBLIC:
        raise AttributeError(f"module 'capsim' has no attribute {name!r}")
    module, attribute = _PUBLIC[name]
    return getattr(importlib.import_module(module), attribute)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))


ENVIRONMENTS = {"capsim/Dressing-v0": "dressing", "capsim/Bathing-v0": "bathing"}
"""Gymnasium environment ids and their task (`capsim.loop.envs.ContourEnv`)."""


def register_envs() -> None:
    """Register the environments with gymnasium (once; a lazy entry point, capsim.loop.envs:ContourEnv)."""
    import gymnasium

    for env_id, task in ENVIRONMENTS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="capsim.loop.envs:ContourEnv", kwargs={"task": task})


class _AfterGymnasium(importlib.abc.MetaPathFinder):
    """Calls `register_envs` once gymnasium has been imported (it finds nothing itself)."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is None or spec.loader is None:
            return spec
        exec_module = spec.loader.exec_module

        def exec_then_register(module):
            exec_module(module)
            register_envs()

        spec.loader.exec_module = exec_then_register
        return spec


if "gymnasium" in sys.modules:
    register_envs()
elif not any(isinstance(f, _AfterGymnasium) for f in sys.meta_path):
    sys.meta_path.insert(0, _AfterGymnasium())
