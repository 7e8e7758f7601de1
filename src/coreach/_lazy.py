"""Modules loaded on first use (``importlib.util.LazyLoader``).

``coreach.kernels`` imports numba, which takes seconds on a loaded machine: a command that only
checks its arguments and configuration files, and refuses them, must not pay for it.
"""

from __future__ import annotations

import importlib.util
import sys
from types import ModuleType

__all__ = ["lazy_module"]


def lazy_module(name: str) -> ModuleType:
    """``name``, imported for real at the first attribute access (then an ordinary module)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.find_spec(name)
    if spec is None or spec.loader is None:
        raise ImportError(f"no module named {name!r}")
    loader = importlib.util.LazyLoader(spec.loader)
    spec.loader = loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    loader.exec_module(module)
    return module
