"""Pure-numpy highway simulator: roadway geometry, dynamics, replay, features and metrics (no torch, no SB3)."""
