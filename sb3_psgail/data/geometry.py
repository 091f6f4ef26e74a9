"""Deprecated alias: moved to :mod:`sb3_psgail.data.ngsim.geometry` (removed in 0.3)."""

from sb3_psgail._deprecation import moved_module

__getattr__, __dir__ = moved_module("sb3_psgail.data.geometry", "sb3_psgail.data.ngsim.geometry")
