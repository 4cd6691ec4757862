"""Functions a higher layer lends to a lower one.

The optimiser reports the stability of the gaits it finds, which takes the
closed-loop simulator, a layer above it. Rather than importing upwards, the
optimiser calls a function registered here by the package's top level
(``gaitopt/__init__.py``), which may import every layer. This module imports
nothing, so registering costs nothing at ``import gaitopt``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

__all__ = ["lookup", "register"]

_HOOKS: dict[str, Callable[..., Any]] = {}


def register(name: str, fn: Callable[..., Any]) -> None:
    """Register ``fn`` as the hook ``name`` (replacing an earlier one)."""
    _HOOKS[name] = fn


def lookup(name: str) -> Callable[..., Any] | None:
    """The hook ``name``, or ``None`` if nothing registered it."""
    return _HOOKS.get(name)
