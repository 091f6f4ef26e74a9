"""Deprecated alias: moved to :mod:`sb3_psgail.sim.step_metrics` (removed in 0.3)."""

from sb3_psgail._deprecation import moved_module

__getattr__, __dir__ = moved_module("sb3_psgail.sim.metrics", "sb3_psgail.sim.step_metrics")
