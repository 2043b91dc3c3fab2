"""tasknet: He, Hashemi, Johansson's event-triggered task switching over distributed estimation, as a
Zenoh-based sensor-network emulator.

Every module's file is where its import name points (tasknet/model/graph.py); the repository's top-level
model/, bus/, agents/, center/, plant/, deploy/ and scenarios/ are links into this folder.  The compiled
hot path (tasknet/native.py) is not switched on here: the role entry points (`python -m tasknet.deploy`,
the `tasknet` command) call `native.install()`, and a library user's process runs the sources.
"""

from typing import TYPE_CHECKING

if TYPE_CHECKING:   # (what a type checker sees; at run time they are imported when first asked for)
    from tasknet.deploy.api import Cluster, Result
    from tasknet.deploy.observe import Observation, observe
    from tasknet.model.faults import Fault

_API = {"Cluster": "deploy.api", "Result": "deploy.api", "observe": "deploy.observe",
        "Observation": "deploy.observe", "Fault": "model.faults"}   # name -> its module
__all__ = ["Cluster", "Fault", "Observation", "Result", "observe"]


def __getattr__(name: str):
    """`from tasknet import Cluster`: the Python API (deploy/api.py, deploy/observe.py, model/faults.Fault),
    imported when first asked for."""
    if name in _API:
        import importlib

        return getattr(importlib.import_module(f"tasknet.{_API[name]}"), name)
    raise AttributeError(f"module 'tasknet' has no attribute {name!r}")
