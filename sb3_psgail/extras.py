"""Optional dependencies: which extra brings each one, and the one-line error when it is missing.

The core install (``pip install sb3-psgail``) trains and evaluates. Plots, videos, TensorBoard logs, Ray and the
``imitation`` interop need an extra; each such feature calls :func:`require` at the point of use, so that importing
any module of the package needs only the core dependencies (``tests/test_packaging.py`` checks this with the optional
packages blocked).
"""

from __future__ import annotations

import importlib
from types import ModuleType

#: Top-level module -> (distribution, the extra of ``pyproject.toml`` that installs it).
EXTRAS: dict[str, tuple[str, str]] = {
    "matplotlib": ("matplotlib", "viz"),
    "imageio": ("imageio", "viz"),
    "imageio_ffmpeg": ("imageio-ffmpeg", "video"),
    "tensorboard": ("tensorboard", "tensorboard"),
    "ray": ("ray", "ray"),
    "imitation": ("imitation", "imitation"),
    "numba": ("numba", "numba"),
}


class MissingExtraError(ImportError):
    """An optional dependency is not installed. The message is one line naming the extra to install.

    :param feature: what the caller was doing, e.g. ``"plotting figures"``
    :param module: the top-level module that failed to import (a key of :data:`EXTRAS`)
    """

    def __init__(self, feature: str, module: str) -> None:
        dist, extra = EXTRAS[module]
        self.extra = extra
        super().__init__(f'{feature} needs {dist}, which is not installed: pip install "sb3-psgail[{extra}]"', name=module)


def require(module: str, feature: str) -> ModuleType:
    """Import an optional module, or raise :class:`MissingExtraError` naming the extra that installs it.

    :param module: the module to import (``"ray"``, ``"matplotlib.figure"``, ...); its top-level name must be a key of
        :data:`EXTRAS`
    :param feature: what needs it, for the message (``"plotting figures"``)
    :return: the imported module
    """
    top = module.partition(".")[0]
    if top not in EXTRAS:
        raise ValueError(f"{module!r} is not an optional dependency; known: {', '.join(sorted(EXTRAS))}")
    try:
        return importlib.import_module(module)
    except ImportError as err:  # chained, so a broken install (not a missing one) still shows its own cause
        raise MissingExtraError(feature, top) from err


def is_available(module: str) -> bool:
    """Whether an optional module imports (without raising).

    :param module: a module whose top-level name is a key of :data:`EXTRAS`
    :return: True if ``require(module, ...)`` would succeed
    """
    try:
        require(module, "probe")
    except MissingExtraError:
        return False
    return True
