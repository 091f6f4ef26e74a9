"""Load the real US-101 CommonRoad scenes, print what they hold, and render one replayed scene to a PNG under runs/.

Run from the repository root: ``python examples/inspect_us101.py [path/to/ngsim_us101_commonroad]``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import imageio.v3 as iio

from sb3_psgail import DrivingVecEnv
from sb3_psgail.data import load_scenes
from sb3_psgail.experts import extract_demonstrations


def main() -> None:
    folder = Path(sys.argv[1] if len(sys.argv) > 1 else "../shared/data/ngsim_us101_commonroad")
    scenes = load_scenes(folder)
    for s in scenes:
        print(f"{s.scene_id:24s} {s.num_vehicles:3d} vehicles, {s.num_frames:4d} frames, {s.roadway.num_lanes} lanes")
    demos = extract_demonstrations(scenes)
    print(f"{sum(len(d) for d in demos)} expert observation-action pairs from {len(demos)} vehicles")
    env = DrivingVecEnv(scenes, n_slots=5, agents_per_scene=5, horizon=40, seed=0)
    env.reset()
    out = Path("runs/examples/us101_scene.png")  # under runs/ (git-ignored), not the repository root
    out.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(out, env.render())
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
