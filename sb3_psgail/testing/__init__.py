"""Hand-built scenes and NGSIM files (``scenes``) and partially observed control tasks (``envs``) for tests,
benchmarks and documentation (no data files needed)."""

from sb3_psgail.testing.scenes import (
    make_leader_follower_scene,
    make_straight_road_scene,
    make_straight_roadway,
    write_random_ngsim_txt,
)

__all__ = ["make_leader_follower_scene", "make_straight_road_scene", "make_straight_roadway", "write_random_ngsim_txt"]
