"""Package namespaces that import their public names on first use.

A package ``__init__`` that imports its submodules makes every import of any of its
modules pay for all of them: ``import safety_filter.options`` would load the QP solvers
and the numba kernels, and the ``stepstone`` command would load them before parsing its
arguments. :func:`lazy_exports` keeps ``from package import Name`` working while loading
``Name``'s module only when the name is first used.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any


def lazy_exports(package: str, exports: Mapping[str, Sequence[str]]
                 ) -> tuple[list[str], Callable[[str], Any]]:
    """``__all__`` and the module ``__getattr__`` of a package whose names load on use.

    Args:
        package: the package's ``__name__``.
        exports: module -> the names the package re-exports from it.

    Returns:
        The sorted public names, and a ``__getattr__`` (PEP 562) that imports a name's
        module, binds the name in the package (later lookups are plain attributes) and
        raises AttributeError for any other name (so ``from package import submodule``
        still imports the submodule).
    """
    home = {name: module for module, names in exports.items() for name in names}

    def __getattr__(name: str) -> Any:  # noqa: N807 (PEP 562's name)
        if name not in home:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(home[name]), name)
        setattr(sys.modules[package], name, value)
        return value

    return sorted(home), __getattr__
