"""The ego × traffic table: PPO egos trained against replay, IDM and PS-GAIL traffic, each evaluated against all three.

**Training.** For each traffic (``replay``, ``idm``, the PS-GAIL model) and seed, a PPO ego (SB3 ``MlpPolicy``, default
hyperparameters except ``n_steps``) is trained on ``TrafficVecEnv`` over the training scenes of US-101 (the split of
``benchmarks/realism/reproduce_paper.py``: sorted file names, every 4th to validation), with the kinematics observation, the
default ``TrafficReward`` and episodes ending on a collision or offroad. Every training has the same budget of env steps.

**Evaluation.** Every ego is evaluated against every traffic on the validation scenes: the same sampled instances
(egos and windows, from one seed) for every cell, deterministic ego actions, full-horizon episodes (no early end, so
every contact is counted). Per cell, means over the episodes of the three seeds:

- ``collisions_per_episode``: contact onsets of the ego, split into ``rear_ended`` (the other vehicle struck the ego's
  rear), ``sideswiped`` (the other vehicle moved sideways into the ego) and ``at_fault`` (front contacts, and side
  contacts where the ego closed the lateral gap; see ``TrafficVecEnv``);
- ``progress_m``: distance the ego travels along its lane per episode;
- ``caused_hard_brakes_per_episode``: hard brakes (≤ -3 m/s²) of traffic vehicles whose leader was the ego;
- ``offroad_rate``: fraction of ego steps offroad.

**Sanity row.** The ego replays its own log (``ego_follows_log``) among log-replay traffic and among PS-GAIL (and IDM)
traffic: collision and offroad rates of the ego and of the traffic.

Run (about 15 CPU-minutes at the default budget)::

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/realism/ego_traffic_table.py \
        --data ../shared/data/ngsim_us101_commonroad \
        --traffic-model benchmarks/results/reproduce_small_v2_full/models/psgail_seed0.zip \
        --out benchmarks/results/ego_traffic_table

The sanity row alone, for several traffic models (``--sanity-models name=path,...``; replay and IDM are always
included), written to ``--out`` as ``sanity.json`` and ``sanity.md``::

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/realism/ego_traffic_table.py --stage sanity \
        --sanity-models psgail=benchmarks/results/reproduce_small_v2_full/models/psgail_seed0.zip \
        --out benchmarks/results/traffic_sanity_long_horizon
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE)]  # benchmarks/ for provenance; realism/ for reproduce_paper

from provenance import git, machine_info  # noqa: E402


def split(data: str) -> tuple[list[Any], list[Any]]:
    from reproduce_paper import load_split

    return load_split(data)


def train_ego(scenes: list[Any], traffic: Any, seed: int, args: argparse.Namespace, path: Path) -> dict[str, Any]:
    """Train one PPO ego and save it; returns the training's wall time and final episode statistics."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from sb3_psgail.traffic import TrafficVecEnv

    env = VecMonitor(
        TrafficVecEnv(
            scenes,
            traffic=traffic,
            n_envs=args.n_envs,
            horizon=args.horizon,
            prime_steps=args.prime_steps,
            observation="kinematics",
            seed=seed,
        )
    )
    start = time.process_time()
    wall = time.perf_counter()
    model = PPO("MlpPolicy", env, n_steps=args.n_steps, seed=seed, device="cpu", verbose=0)
    model.learn(args.timesteps)
    model.save(path)
    ep = list(model.ep_info_buffer)
    return {
        "cpu_s": time.process_time() - start,
        "wall_s": time.perf_counter() - wall,
        "timesteps": int(model.num_timesteps),
        "ep_rew_mean_last_100": float(np.mean([e["r"] for e in ep])) if ep else None,
        "ep_len_mean_last_100": float(np.mean([e["l"] for e in ep])) if ep else None,
    }


def evaluation_env(scenes: list[Any], traffic: Any, args: argparse.Namespace, follows_log: bool, simulator: Any) -> Any:
    """The env of the table's (and the sanity row's) episodes: fixed horizon, no early end, the kinematics table."""
    from sb3_psgail.traffic import TrafficVecEnv

    return TrafficVecEnv(
        scenes, traffic=traffic, n_envs=args.n_envs, horizon=args.horizon, prime_steps=args.prime_steps,
        observation="kinematics", terminate_on_collision=False, terminate_on_offroad=False,
        ego_follows_log=follows_log, seed=args.eval_seed, simulator=simulator,
    )  # fmt: skip


def evaluate_cell(
    scenes: list[Any], traffic: Any, ego: Any, args: argparse.Namespace, follows_log: bool = False, simulator: Any = None
) -> dict[str, float]:
    """Run ``args.eval_rounds`` rounds of ``args.n_envs`` full-horizon episodes and sum the outcomes.

    :param simulator: a simulator over ``scenes`` shared by the cells (its log projections are computed once)
    """
    env = evaluation_env(scenes, traffic, args, follows_log, simulator)
    obs = env.reset()
    tot = dict.fromkeys(
        ("episodes", "ego_steps", "ego_colliding_steps", "ego_offroad_steps", "rear_ended", "front", "side",
         "sideswiped", "progress_m",
         "traffic_steps", "traffic_colliding_steps", "traffic_offroad_steps", "traffic_hard_brakes", "caused_hard_brakes",
         "episodes_with_collision"),
        0.0,
    )  # fmt: skip
    hit = np.zeros(args.n_envs, dtype=bool)
    for _ in range(args.eval_rounds * args.horizon):  # every slot ends at the same step (fixed horizon, no early end)
        actions = np.zeros((args.n_envs, 2), np.float32) if ego is None else ego.predict(obs, deterministic=True)[0]
        obs, _, dones, infos = env.step(actions)
        for i, info in enumerate(infos):
            tot["ego_steps"] += 1
            tot["ego_colliding_steps"] += info["is_colliding"]
            tot["ego_offroad_steps"] += info["is_offroad"]
            tot["progress_m"] += info["progress"]
            if info["collision_kind"] is not None:
                tot[info["collision_kind"]] += 1
                hit[i] = True
            tot["traffic_steps"] += info["n_traffic"]
            tot["traffic_colliding_steps"] += info["traffic_colliding"]
            tot["traffic_offroad_steps"] += info["traffic_offroad"]
            tot["traffic_hard_brakes"] += info["traffic_hard_brakes"]
            tot["caused_hard_brakes"] += info["traffic_hard_brakes_caused"]
            if dones[i]:
                tot["episodes"] += 1
                tot["episodes_with_collision"] += hit[i]
                hit[i] = False
    n = tot["episodes"]
    return {
        **{k: float(v) for k, v in tot.items()},
        "collisions_per_episode": (tot["rear_ended"] + tot["front"] + tot["side"] + tot["sideswiped"]) / n,
        "rear_ended_per_episode": tot["rear_ended"] / n,
        "sideswiped_per_episode": tot["sideswiped"] / n,
        "at_fault_per_episode": (tot["front"] + tot["side"]) / n,
        "episode_collision_rate": tot["episodes_with_collision"] / n,
        "ego_collision_rate": tot["ego_colliding_steps"] / tot["ego_steps"],
        "ego_offroad_rate": tot["ego_offroad_steps"] / tot["ego_steps"],
        "progress_m": tot["progress_m"] / n,
        "caused_hard_brakes_per_episode": tot["caused_hard_brakes"] / n,
        "traffic_collision_rate": tot["traffic_colliding_steps"] / max(tot["traffic_steps"], 1),
        "traffic_offroad_rate": tot["traffic_offroad_steps"] / max(tot["traffic_steps"], 1),
        "traffic_hard_brake_rate": tot["traffic_hard_brakes"] / max(tot["traffic_steps"], 1),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default="../shared/data/ngsim_us101_commonroad")
    p.add_argument("--traffic-model", default="benchmarks/results/reproduce_small_v2_full/models/psgail_seed0.zip")
    p.add_argument("--out", default="benchmarks/results/ego_traffic_table")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--timesteps", type=int, default=20_480, help="PPO env steps per ego")
    p.add_argument("--n-envs", type=int, default=8)
    p.add_argument("--n-steps", type=int, default=256)
    p.add_argument("--horizon", type=int, default=40, help="steps per episode (4 s, as the traffic model was trained)")
    p.add_argument("--prime-steps", type=int, default=5)
    p.add_argument("--eval-rounds", type=int, default=8, help="rounds of n_envs episodes per evaluation cell")
    p.add_argument("--eval-seed", type=int, default=1000)
    p.add_argument(
        "--stage",
        choices=("all", "train", "evaluate", "sanity"),
        default="all",
        help="train: only the egos (skipping saved ones); evaluate: only the table, from the saved egos; sanity: only "
        "the sanity row, for replay, IDM and each of --sanity-models",
    )
    p.add_argument(
        "--sanity-models",
        default="",
        help="sanity stage: comma-separated name=model.zip traffic models (default: psgail=--traffic-model)",
    )
    p.add_argument("--train-against", default="replay,idm,psgail", help="traffics to train egos against (train stage)")
    args = p.parse_args()
    import torch as th

    th.set_num_threads(1)
    out = Path(args.out)
    (out if args.stage == "sanity" else out / "models").mkdir(parents=True, exist_ok=True)
    run: dict[str, Any] = {
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "cwd": os.getcwd(),
        "git_commit": git("rev-parse", "HEAD"),
        "git_dirty": [ln for ln in git("status", "--porcelain").splitlines() if ln],
        "machine": machine_info(torch=th.__version__, torch_threads=th.get_num_threads()),
        "args": vars(args),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    import gymnasium
    import stable_baselines3

    import sb3_psgail

    run["machine"].update(sb3_psgail=sb3_psgail.__version__, stable_baselines3=stable_baselines3.__version__,
                          gymnasium=gymnasium.__version__)  # fmt: skip
    train, val = split(args.data)
    run["split"] = {"train": [s.scene_id for s in train], "validation": [s.scene_id for s in val]}
    from sb3_psgail.traffic import make_traffic

    if args.stage == "sanity":
        sanity_only(val, args, run, out)
        return
    traffics = {"replay": "replay", "idm": "idm", "psgail": args.traffic_model}
    drivers = {name: make_traffic(spec) for name, spec in traffics.items()}  # the model file is read once
    run["training"] = {}
    if args.stage in ("all", "train"):
        for name in args.train_against.split(","):
            for seed in range(args.seeds):
                key = f"{name}_seed{seed}"
                if (out / "models" / f"ppo_vs_{key}.zip").exists() and (out / "training" / f"{key}.json").exists():
                    continue  # trained by an earlier (interrupted or parallel) run
                info = train_ego(train, drivers[name], seed, args, out / "models" / f"ppo_vs_{key}.zip")
                info["command"] = run["command"]
                (out / "training").mkdir(exist_ok=True)
                (out / "training" / f"{key}.json").write_text(json.dumps(info, indent=2))
                print(key, info, flush=True)
        if args.stage == "train":
            return
    # the egos trained so far (a stage-train run may have been cut short): each row says how many seeds it has
    seeds = {
        name: [
            s
            for s in range(args.seeds)
            if (out / "models" / f"ppo_vs_{name}_seed{s}.zip").exists()
            and (out / "training" / f"{name}_seed{s}.json").exists()
        ]
        for name in drivers
    }
    run["seeds_evaluated"] = seeds
    for name in drivers:
        for seed in seeds[name]:
            key = f"{name}_seed{seed}"
            run["training"][key] = json.loads((out / "training" / f"{key}.json").read_text())
    from stable_baselines3 import PPO

    from sb3_psgail.sim.simulator import Simulator

    sim = Simulator(val)
    cells: dict[str, Any] = {}
    for trained in drivers:
        for seed in seeds[trained]:
            ego = PPO.load(out / "models" / f"ppo_vs_{trained}_seed{seed}.zip", device="cpu")
            for name, driver in drivers.items():
                cells[f"{trained}_seed{seed}|{name}"] = evaluate_cell(val, driver, ego, args, simulator=sim)
                print(trained, seed, name, {k: round(v, 4) for k, v in cells[f"{trained}_seed{seed}|{name}"].items()
                                            if "per_episode" in k or k == "progress_m"}, flush=True)  # fmt: skip
    sanity = {
        name: evaluate_cell(val, driver, None, args, follows_log=True, simulator=sim) for name, driver in drivers.items()
    }
    run["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    run["load_average_end"] = os.getloadavg()
    table = summarise(cells, list(drivers), seeds)
    result = {"run": run, "cells": cells, "table": table, "sanity": sanity}
    tmp = out / "results.json.tmp"
    tmp.write_text(json.dumps(result, indent=2))
    tmp.replace(out / "results.json")
    (out / "table.md").write_text(markdown(table, sanity, list(drivers), seeds))
    print(markdown(table, sanity, list(drivers), seeds))


def sanity_only(val: list[Any], args: argparse.Namespace, run: dict[str, Any], out: Path) -> None:
    """The sanity row for replay, IDM and every ``--sanity-models`` traffic; writes ``sanity.json`` and ``sanity.md``."""
    from sb3_psgail.sim.simulator import Simulator
    from sb3_psgail.traffic import make_traffic

    traffics: dict[str, str] = {"replay": "replay", "idm": "idm"}
    for item in [v for v in args.sanity_models.split(",") if v] or [f"psgail={args.traffic_model}"]:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise SystemExit(f"--sanity-models: expected name=path.zip, got {item!r}")
        traffics[name] = path
    run["traffic_models"] = traffics
    sim = Simulator(val)
    sanity: dict[str, Any] = {}
    for name, spec in traffics.items():
        cpu = time.process_time()
        sanity[name] = evaluate_cell(val, make_traffic(spec), None, args, follows_log=True, simulator=sim)
        sanity[name]["cpu_s"] = time.process_time() - cpu
        print(name, {k: round(v, 4) for k, v in sanity[name].items() if k.endswith("rate")}, flush=True)
    run["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    run["load_average_end"] = os.getloadavg()
    tmp = out / "sanity.json.tmp"
    tmp.write_text(json.dumps({"run": run, "sanity": sanity}, indent=2))
    tmp.replace(out / "sanity.json")
    text = "\n".join(markdown({}, sanity, list(traffics), {}, sanity_only=True).splitlines()[2:]) + "\n"
    (out / "sanity.md").write_text(text)
    print(text)


METRICS = (
    "collisions_per_episode", "rear_ended_per_episode", "at_fault_per_episode", "progress_m",
    "caused_hard_brakes_per_episode", "ego_offroad_rate", "traffic_collision_rate",
)  # fmt: skip


def summarise(cells: dict[str, Any], names: list[str], seeds: dict[str, list[int]]) -> dict[str, Any]:
    """Mean and standard deviation over the seeds of each (trained against, evaluated against) cell."""
    table: dict[str, Any] = {}
    for trained in names:
        if not seeds[trained]:
            continue
        for name in names:
            rows = [cells[f"{trained}_seed{s}|{name}"] for s in seeds[trained]]
            table[f"{trained}|{name}"] = {
                m: {"mean": float(np.mean([r[m] for r in rows])), "std": float(np.std([r[m] for r in rows])),
                    "per_seed": [r[m] for r in rows]}
                for m in METRICS
            }  # fmt: skip
    return table


def markdown(
    table: dict[str, Any], sanity: dict[str, Any], names: list[str], seeds: dict[str, list[int]], sanity_only: bool = False
) -> str:
    lines = [
        "| ego trained vs (seeds) | evaluated vs | collisions / ep | rear-ended / ep | at fault / ep | progress [m] | "
        "caused hard brakes / ep | ego offroad |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for trained in [] if sanity_only else names:
        if not seeds[trained]:
            lines.append(f"| {trained} (0) | — | not trained in the budget | | | | | |")
            continue
        for name in names:
            c = table[f"{trained}|{name}"]

            def f(m: str, digits: int = 3, c: dict[str, Any] = c) -> str:
                return f"{c[m]['mean']:.{digits}f} ± {c[m]['std']:.{digits}f}"

            lines.append(
                f"| {trained} ({len(seeds[trained])}) | {name} | {f('collisions_per_episode')} | "
                f"{f('rear_ended_per_episode')} | "
                f"{f('at_fault_per_episode')} | {f('progress_m', 1)} | {f('caused_hard_brakes_per_episode')} | "
                f"{f('ego_offroad_rate')} |"
            )
    lines += [
        "",
        "Sanity: the ego replays its own log.",
        "",
        "| traffic | ego collision rate | ego offroad rate | ego collisions / ep | traffic collision rate | "
        "traffic offroad rate | traffic hard-brake rate |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in names:
        s = sanity[name]
        lines.append(
            f"| {name} | {s['ego_collision_rate']:.4f} | {s['ego_offroad_rate']:.4f} | {s['collisions_per_episode']:.3f} | "
            f"{s['traffic_collision_rate']:.4f} | {s['traffic_offroad_rate']:.4f} | {s['traffic_hard_brake_rate']:.4f} |"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
