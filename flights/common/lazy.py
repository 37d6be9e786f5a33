"""Lazy package attributes (PEP 562): a package's public API, imported on first use.

``mission``, ``perception``, ``sim`` and ``flights`` each name their public
objects in their ``__init__`` without importing the modules that define them,
so ``import sim`` does not start JSBSim and ``import perception`` does not load
ONNX Runtime until something is used.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping


def lazy_getattr(package: str, where: Mapping[str, str]) -> Callable[[str], object]:
    """A module ``__getattr__`` for ``package``: ``where[name]`` is the module that defines ``name``.

    The object is imported on first access and then kept on the package, so
    later accesses are plain attribute lookups.
    """

    def __getattr__(name: str):
        try:
            module = where[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = getattr(importlib.import_module(module), name)
        setattr(sys.modules[package], name, value)
        return value

    return __getattr__
