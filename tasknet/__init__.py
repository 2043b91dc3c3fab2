"""tasknet: He, Hashemi, Johansson's event-triggered task switching over distributed estimation, as a
Zenoh-based sensor-network emulator.

The packages live at the repository's top level (model/, bus/, agents/, center/, plant/, deploy/,
scenarios/) and are installed under this one name (pyproject.toml: package-dir), so `pip install`
shadows no one's `model` or `bus`.  Run from a checkout (an editable install), this package also
looks in the repository's top level.
"""

from pathlib import Path

_checkout = Path(__file__).resolve().parent.parent
if (_checkout / "pyproject.toml").is_file() and (_checkout / "model" / "system.py").is_file():
    __path__.append(str(_checkout))   # noqa: F821  (a package's __path__)

from tasknet import native as _native  # noqa: E402  (the compiled hot path, while it is fresh)

_native.install()

_API = {"Cluster": "api", "Result": "api", "observe": "observe", "Observation": "observe"}   # name -> deploy/ module
__all__ = list(_API)


def __getattr__(name: str):
    """`from tasknet import Cluster`: the Python API (deploy/api.py, deploy/observe.py), imported when first asked
    for."""
    if name in _API:
        import importlib

        return getattr(importlib.import_module(f"tasknet.deploy.{_API[name]}"), name)
    raise AttributeError(f"module 'tasknet' has no attribute {name!r}")
