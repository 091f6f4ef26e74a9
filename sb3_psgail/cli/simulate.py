"""The ``simulate`` sub-command: an ego among traffic, rendered to a video, with the ego's and the traffic's rates."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np

from sb3_psgail.cli.config import SimulateArgs
from sb3_psgail.traffic import Ego, TrafficVecEnv


def simulate_command(args: SimulateArgs, scenes: Sequence[Any]) -> dict[str, float]:
    """Run ``args.episodes`` full-horizon episodes (no early end), render the first, print and return the rates.

    :param args: the command's options
    :param scenes: the recordings
    :return: the rates printed (name -> value)
    """
    ego = Ego(args.ego)
    render = args.output is not None and args.output.lower() != "none"
    if render and Path(str(args.output)).suffix.lower() not in (".gif", ".mp4"):
        raise ValueError(f"--output must end in .gif or .mp4 (or be 'none'), got {args.output!r}")
    ego_kwargs: dict[str, Any] = {}
    if args.ego_id is not None:
        try:
            ego_kwargs["ego"] = int(args.ego_id)
        except ValueError:
            raise ValueError(f"--ego-id must be an integer vehicle id, got {args.ego_id!r}") from None
    env = TrafficVecEnv(
        scenes, traffic=args.traffic, horizon=args.horizon, prime_steps=args.prime_steps, seed=args.seed,
        terminate_on_collision=False, terminate_on_offroad=False, **ego_kwargs, **ego.env_kwargs,
    )  # fmt: skip
    keys = ("steps", "colliding", "offroad", "rear_ended", "front", "side", "sideswiped", "progress", "traffic_steps",
            "traffic_colliding", "traffic_offroad", "traffic_hard_brakes", "caused")  # fmt: skip
    tot = dict.fromkeys(keys, 0.0)
    frames = []
    obs = env.reset()
    for episode in range(args.episodes):
        ego.reset(env)
        for _ in range(env.horizon):
            if render and episode == 0:
                frames.append(env.render())
            obs, _, dones, infos = env.step(ego.act(cast(np.ndarray, obs), env))
            info = infos[0]
            tot["steps"] += 1
            tot["colliding"] += info["is_colliding"]
            tot["offroad"] += info["is_offroad"]
            tot["progress"] += info["progress"]
            if info["collision_kind"] is not None:
                tot[info["collision_kind"]] += 1
            tot["traffic_steps"] += info["n_traffic"]
            tot["traffic_colliding"] += info["traffic_colliding"]
            tot["traffic_offroad"] += info["traffic_offroad"]
            tot["traffic_hard_brakes"] += info["traffic_hard_brakes"]
            tot["caused"] += info["traffic_hard_brakes_caused"]
            if dones[0]:
                break
    n_traffic = max(tot["traffic_steps"], 1.0)
    rates = {
        "ego_collision_rate": tot["colliding"] / tot["steps"],
        "ego_offroad_rate": tot["offroad"] / tot["steps"],
        "ego_rear_ended_per_episode": tot["rear_ended"] / args.episodes,
        "ego_sideswiped_per_episode": tot["sideswiped"] / args.episodes,
        "ego_at_fault_per_episode": (tot["front"] + tot["side"]) / args.episodes,
        "ego_progress_m_per_episode": tot["progress"] / args.episodes,
        "traffic_collision_rate": tot["traffic_colliding"] / n_traffic,
        "traffic_offroad_rate": tot["traffic_offroad"] / n_traffic,
        "traffic_hard_brake_rate": tot["traffic_hard_brakes"] / n_traffic,
        "traffic_hard_brakes_caused_by_ego_per_episode": tot["caused"] / args.episodes,
    }
    print(f"ego {ego.name} in {env.traffic.name} traffic: {args.episodes} episode(s) of {args.horizon} steps")
    for name, value in rates.items():
        print(f"  {name:48s} {value:.4f}")
    if render:
        from sb3_psgail.visualization import write_video

        path = write_video(np.stack(cast(list[np.ndarray], frames)), str(args.output), fps=args.fps)
        print(f"wrote {len(frames)} frames to {path}")
    return rates
