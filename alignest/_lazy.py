"""Public names of a package resolved on first use (PEP 562 module ``__getattr__``).

A package whose ``__init__`` must stay cheap to import (``alignest``,
``alignest.stars``: building the command-line parsers imports them, issue 14) maps
each public name to the submodule that defines it and hands the map to
:func:`lazy_names`, which returns the package's ``__getattr__`` and ``__dir__``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_names(package: str, namespace: dict, api: Mapping[str, str]
               ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package``, whose globals are ``namespace``.

    ``api`` maps a public name to the module defining it (relative to ``package``,
    e.g. ``".catalog"``). The first access imports that module and stores the value in
    ``namespace``, so later look-ups do not reach ``__getattr__``.
    """

    def __getattr__(name: str) -> Any:
        try:
            module = api[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = getattr(importlib.import_module(module, package), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(api))

    return __getattr__, __dir__
