"""Lazy re-exports for package ``__init__`` modules (PEP 562), so importing a package loads no heavy module."""

from __future__ import annotations

import importlib
from typing import Any, Callable


def lazy_exports(package: str, names: dict[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``names`` maps a public name to the submodule (relative to ``package``) that defines it.

    Returns the module's ``__getattr__`` and ``__dir__``."""

    def __getattr__(name: str) -> Any:
        if name not in names:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(f"{package}.{names[name]}"), name)

    def __dir__() -> list[str]:
        return sorted(names)

    return __getattr__, __dir__
