"""Deprecated alias: moved to :mod:`sb3_psgail.experts.demonstrations` (removed in 0.3)."""

from sb3_psgail._deprecation import moved_module

__getattr__, __dir__ = moved_module("sb3_psgail.data.demonstrations", "sb3_psgail.experts.demonstrations")
