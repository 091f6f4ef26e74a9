"""Deprecated alias: moved to :mod:`sb3_psgail.experiments.sweep` (removed in 0.3)."""

from sb3_psgail._deprecation import moved_module

__getattr__, __dir__ = moved_module("sb3_psgail.common.sweep", "sb3_psgail.experiments.sweep")
