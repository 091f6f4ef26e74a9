"""Aliases for modules that moved: the old path keeps working for one release and warns when a name is taken from it."""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable, Collection
from typing import Any


def moved_module(
    old: str, new: str, removal: str = "0.3", names: Collection[str] | None = None
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for a module ``old`` whose contents now live in ``new``.

    The target is imported on first attribute access, not at import time, so an alias in a lower layer adds no
    import arrow back up (the layers contract in ``pyproject.toml`` stays exact).

    :param old: the deprecated module's dotted name
    :param new: the dotted name of the module that holds the contents now
    :param removal: the release that drops the alias
    :param names: the names ``old`` exported, when only those resolve (any other raises AttributeError); None: every
        public name of ``new``
    """

    def __getattr__(name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        if names is not None and name not in names:
            raise AttributeError(f"module {old!r} has no attribute {name!r}")
        target = importlib.import_module(new)
        try:
            value = getattr(target, name)
        except AttributeError:
            raise AttributeError(f"module {old!r} has no attribute {name!r} (it moved to {new!r})") from None
        warnings.warn(
            f"{old}.{name} moved to {new}.{name}; the old path is removed in {removal}",
            DeprecationWarning,
            stacklevel=2,
        )
        return value

    def __dir__() -> list[str]:
        if names is not None:
            return sorted(names)
        target = importlib.import_module(new)
        return sorted(getattr(target, "__all__", [n for n in vars(target) if not n.startswith("_")]))

    return __getattr__, __dir__
