"""Expert demonstrations: the logged vehicles replayed through the simulator into (observation, action) pairs."""

from sb3_psgail.experts.demonstrations import (
    Demonstration,
    extract_demonstrations,
    keep_controllable,
    stack_demonstrations,
    to_imitation_trajectories,
)

__all__ = ["Demonstration", "extract_demonstrations", "keep_controllable", "stack_demonstrations", "to_imitation_trajectories"]
