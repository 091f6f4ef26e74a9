"""Shared machinery of the long-horizon experiments: data on both roads, one training env, training, 20 s evaluation.

Data (all at 10 Hz):

- **US-101**: the 21 CommonRoad scenes of ``../shared/data/ngsim_us101_commonroad``, split as the reproduction
  splits them (``benchmarks/reproduce_paper.py``: sorted file names, every 4th to validation: 16 / 5).
- **I-80 pairs**: the 70 car-following pairs of ``../shared/data/ngsim_i80_pairs``, sorted by start time (first
  frame, then file name); the last :data:`N_VAL_PAIRS` are validation and never trained on. Only the follower (the
  first id of ``trajectories-i80-pair-<follower>-<leader>``) is controlled or used as an expert: its leader's own
  leader is not in the file, so the leader's braking cannot be imitated from what it observes.
- **Synthetic long road**: :data:`SYNTH` (2 km, 5 lanes, an on-ramp whose queue stops and goes, 100 s recorded,
  about 600 vehicles, more than 300 present over a 20 s window); generator seed 0 for training, seed 1 for
  validation. Its expert pairs are subsampled (by vehicle) to :data:`SYNTH_MAX_PAIRS` so that one recording does
  not outweigh the real data in the discriminator's expert set.

One :class:`~sb3_psgail.envs.DrivingVecEnv` holds every training scene. With ``min_horizon`` its episodes follow the
data: ``horizon`` steps where the recording allows (I-80 pairs, the long road), as long as the recording lasts on the
US-101 scenes. ``scene_weights`` give each road a share of the controlled vehicles (:data:`DEFAULT_SHARES`), split
evenly over its scenes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "benchmarks"))
DATA = REPO / ".." / "shared" / "data"
US101 = DATA / "ngsim_us101_commonroad"
I80 = DATA / "ngsim_i80_pairs"
N_VAL_PAIRS = 14
PRIME = 5
#: The synthetic long road: 2 km, on-ramp traffic heavy enough to queue (about 12 % of vehicle-frames below 5 m/s)
SYNTH: dict[str, Any] = {
    "road_length": 2000.0,
    "duration": 100.0,
    "ramp_start": 600.0,
    "ramp_end": 750.0,
    "inflow": 0.6,
    "ramp_inflow": 0.5,
}
SYNTH_MAX_PAIRS = 30_000
SYNTH_CACHE = Path(os.environ.get("SB3_PSGAIL_SYNTH_CACHE", Path.home() / ".cache" / "sb3_psgail" / "synthetic"))
#: Held out of the training data for checkpoint selection (never the validation data): the last US-101 training
#: scenes by file name and the latest I-80 training pairs by start time
N_SELECT_US101 = 3
N_SELECT_PAIRS = 7
#: Share of the controlled vehicles per road in the training env
DEFAULT_SHARES = {"us101": 0.5, "i80": 0.5, "synthetic": 0.0}


# ----------------------------------------------------------------------------------------------------------------------
# data
def follower_id(scene: Any) -> int:
    """The follower's vehicle id of an I-80 pair (the library's rule: the file name's first id)."""
    from sb3_psgail.data.sources import pair_follower_id

    return pair_follower_id(scene)


def follower_mask(scene: Any) -> np.ndarray:
    """The follower of an I-80 pair as a mask over its vehicles (the library's ``controlled=follower`` rule)."""
    from sb3_psgail.data.sources import follower_mask as mask

    return mask(scene)


def load_pairs() -> tuple[list[Any], list[Any]]:
    """I-80 pairs ``(train, validation)``: sorted by start time, the last :data:`N_VAL_PAIRS` to validation."""
    from sb3_psgail.data import load_scenes

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pairs = list(load_scenes(str(I80.resolve()), ignore_unknown=True))
    pairs.sort(key=lambda s: (int(s.first_frame), Path(s.source).name))
    return pairs[:-N_VAL_PAIRS], pairs[-N_VAL_PAIRS:]


def load_us101() -> tuple[list[Any], list[Any]]:
    from reproduce_paper import load_split

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_split(str(US101.resolve()))


def load_synthetic(seed: int, **overrides: Any) -> list[Any]:
    """The synthetic long road :data:`SYNTH` of generator ``seed`` (``overrides``: other config fields, e.g.
    ``on_ramp=False``)."""
    from sb3_psgail.data.synthetic import SyntheticConfig, synthetic_scenes

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        config = SyntheticConfig.large(**{**SYNTH, **overrides}, seed=seed)
        return list(synthetic_scenes(config, cache_dir=SYNTH_CACHE))


@dataclasses.dataclass
class TrainingSet:
    scenes: list[Any]
    masks: list[np.ndarray | None]
    weights: list[float]
    road: list[str]


def selection_split() -> tuple[list[Any], list[Any]]:
    """The scenes held out of training for checkpoint selection: ``(US-101 scenes, I-80 pairs)``."""
    us, _ = load_us101()
    pairs, _ = load_pairs()
    us = sorted(us, key=lambda s: Path(s.source).name)
    return us[-N_SELECT_US101:], pairs[-N_SELECT_PAIRS:]


def training_set(shares: dict[str, float], hold_out_selection: bool = False, mirror: bool = False) -> TrainingSet:
    """Every training scene of the roads with a positive share, their controllable masks and scene weights.

    With ``hold_out_selection`` the scenes of :func:`selection_split` are left out (of the env and the experts); with
    ``mirror`` every training scene is followed by its mirror image (:func:`sb3_psgail.data.augment.mirror_scene`),
    each road keeping its share.
    """
    parts: list[tuple[str, list[Any], list[np.ndarray | None]]] = []
    held = set()
    if hold_out_selection:
        sel_us, sel_pairs = selection_split()
        held = {s.scene_id for s in [*sel_us, *sel_pairs]}
    if shares.get("us101", 0) > 0:
        train, _ = load_us101()
        train = [s for s in train if s.scene_id not in held]
        parts.append(("us101", train, [None] * len(train)))
    if shares.get("i80", 0) > 0:
        train, _ = load_pairs()
        train = [s for s in train if s.scene_id not in held]
        parts.append(("i80", train, [follower_mask(s) for s in train]))
    if shares.get("synthetic", 0) > 0:
        train = load_synthetic(0)
        parts.append(("synthetic", train, [None] * len(train)))
    if mirror:
        from sb3_psgail.data.augment import with_mirror_images

        parts = [(road, with_mirror_images(scenes), [m for m in masks for _ in (0, 1)]) for road, scenes, masks in parts]
    from sb3_psgail.data.sources import scene_weights

    out = TrainingSet([], [], [], [])
    for road, scenes, masks in parts:
        out.scenes += scenes
        out.masks += masks
        out.road += [road] * len(scenes)
    # each road's share over its scenes (normalised: the shares in use sum to 1, as before)
    out.weights = scene_weights([len(p[1]) for p in parts], [shares[p[0]] for p in parts])
    return out


def demonstrations(ts: TrainingSet, sim: Any, seed: int = 0) -> tuple[list[Any], dict[str, int]]:
    """Expert tracks of the controllable vehicles (the followers on I-80), synthetic ones subsampled by vehicle."""
    from sb3_psgail.experts.demonstrations import extract_demonstrations

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        demos = extract_demonstrations(ts.scenes, simulator=sim)
    from sb3_psgail.experts import keep_controllable

    road_of = {scene.scene_id: road for scene, road in zip(ts.scenes, ts.road, strict=True)}
    keep = keep_controllable(demos, ts.scenes, ts.masks)
    synth = [d for d in keep if road_of[d.scene_id] == "synthetic"]
    if sum(len(d) for d in synth) > SYNTH_MAX_PAIRS:
        rng = np.random.default_rng(seed)
        order = rng.permutation(len(synth))
        chosen, total = set(), 0
        for i in order:
            if total >= SYNTH_MAX_PAIRS:
                break
            chosen.add(i)
            total += len(synth[i])
        dropped = {id(synth[i]) for i in range(len(synth)) if i not in chosen}
        keep = [d for d in keep if id(d) not in dropped]
    counts: dict[str, int] = {}
    for d in keep:
        counts[road_of[d.scene_id]] = counts.get(road_of[d.scene_id], 0) + len(d)
    return keep, counts


# ----------------------------------------------------------------------------------------------------------------------
# models
def trainer_kwargs_name() -> str:
    """``discriminator_trainer_kwargs`` after the rename, ``critic_trainer_kwargs`` before it."""
    import inspect

    from sb3_psgail.adversarial.trainer import AdversarialTrainer  # type: ignore[attr-defined]

    params = inspect.signature(AdversarialTrainer.__init__).parameters
    return "discriminator_trainer_kwargs" if "discriminator_trainer_kwargs" in params else "critic_trainer_kwargs"


def parse_models(items: list[str], option: str = "--models") -> dict[str, tuple[Any, Path]]:
    """``NAME=ZIP`` items (empty ones skipped) -> name -> (algorithm class, resolved zip). The class is named by the
    name's first word (``psgail_...``, ``gail_...``, ``rail_...``); a relative path is taken from the repository root.

    :raises FileNotFoundError: a zip that is not there, named with its item
    """
    methods: dict[str, tuple[Any, Path]] = {}
    for item in filter(None, items):  # once per model
        name, path = item.split("=", 1)
        full = Path(path) if Path(path).is_absolute() else REPO / path
        if not full.is_file():
            raise FileNotFoundError(f"{option}: {name}: no model zip at {full}")
        methods[name] = (algo_class(name.split("_")[0]), full.resolve())
    return methods


def algo_class(algo: str) -> Any:
    from sb3_psgail.adversarial import GAIL, PSGAIL, RAIL

    return {"psgail": PSGAIL, "gail": GAIL, "rail": RAIL}[algo]


# ----------------------------------------------------------------------------------------------------------------------
# evaluation
def i80_instances(sim: Any, horizon: int, every_s: float | None = None) -> list[Any]:
    """The follower of each pair, controlled from ``PRIME`` frames after its first frame (and, with ``every_s``,
    again every ``every_s`` seconds while ``horizon`` steps remain)."""
    from sb3_psgail.sim.simulator import InstanceSpec

    specs = []
    for k, scene in enumerate(sim.scenes):
        v = int(np.flatnonzero(follower_mask(scene))[0])
        first, last = scene.present_span()
        start = int(first[v]) + PRIME
        while start + horizon <= int(last[v]):
            specs.append(InstanceSpec(scene=k, start=start, controlled=np.array([v], dtype=np.int64), horizon=horizon))
            if every_s is None:
                break
            start += round(every_s / scene.dt)
    return specs


def _at(df: pd.DataFrame, step: int) -> pd.DataFrame:
    return df[df["step"] == step]


def i80_metrics(df: pd.DataFrame, horizon: int = 200) -> dict[str, float]:
    """The issue's 20 s car-following metrics of one evaluation (one row per step of each follower)."""
    from sb3_psgail.evaluation import rmse_by_horizon

    out: dict[str, float] = {}
    marks = [s for s in (5, 10, 15, 20) if s * 10 <= horizon]
    table = rmse_by_horizon(df, marks)
    for s, pos, spd in zip(table.index, table["rmse_position"], table["rmse_speed"], strict=True):
        out[f"rmse_pos_{s:g}s"] = float(pos)
        out[f"rmse_speed_{s:g}s"] = float(spd)
    end = _at(df, horizon)
    out["speed_bias_end"] = float((end["speed"] - end["logged_speed"]).mean())
    out["collision_frac"] = float(df["is_colliding"].mean())
    out["offroad_frac"] = float(df["is_offroad"].mean())
    out["hard_brake_frac"] = float(df["hard_brake"].mean())
    out["hard_accel_frac"] = float(np.mean(np.abs(df["accel"].to_numpy()) > 3.0))
    out["n_rollouts"] = int(df.groupby(["rollout"]).ngroups)
    return out


def diagnostics_per_second(df: pd.DataFrame) -> dict[str, list[float]]:
    """Over the rollout's time, once per second: speed bias, gap to the nearest object (model and log), lateral drift
    (RMS lane-offset error), and the fractions colliding and off road."""
    steps = np.arange(10, int(df["step"].max()) + 1, 10)
    g = df[df["step"].isin(steps)].groupby("step")
    lat = (df["lane_offset"] - df["logged_lane_offset"]) ** 2
    return {
        "t_s": [float(s) / 10 for s in steps],
        "speed_bias": g.apply(lambda d: float((d["speed"] - d["logged_speed"]).mean())).tolist(),
        "speed_rmse": g.apply(lambda d: float(np.sqrt(((d["speed"] - d["logged_speed"]) ** 2).mean()))).tolist(),
        "gap_median": g["distance_to_nearest_object"].median().astype(float).tolist(),
        "gap_median_log": g["logged_distance_to_nearest_object"].median().astype(float).tolist(),
        "lateral_rmse": np.sqrt(lat[df["step"].isin(steps)].groupby(df["step"]).mean()).astype(float).tolist(),
        "colliding": g["is_colliding"].mean().astype(float).tolist(),
        "offroad": g["is_offroad"].mean().astype(float).tolist(),
    }


def us101_metrics(df: pd.DataFrame, horizon: int = 50) -> dict[str, float]:
    from sb3_psgail.evaluation import emergent_rates, rmse_by_horizon

    table = rmse_by_horizon(df, [horizon / 10])
    out = {
        f"rmse_pos_{horizon / 10:g}s": float(table["rmse_position"].iloc[0]),
        f"rmse_speed_{horizon / 10:g}s": float(table["rmse_speed"].iloc[0]),
    }
    out.update({k: float(v) for k, v in emergent_rates(df).items()})
    out["hard_accel_frac"] = float(np.mean(np.abs(df["accel"].to_numpy()) > 3.0))
    out["n_rollouts"] = int(df.groupby(["rollout"]).ngroups)
    return out


@dataclasses.dataclass
class Validation:
    """Simulators over the validation data, built once per process."""

    i80: Any
    us101: Any
    synthetic: Any | None = None


_VAL: dict[bool, Validation] = {}


def validation(with_synthetic: bool = False) -> Validation:
    from sb3_psgail.sim.simulator import Simulator

    if with_synthetic not in _VAL:
        _, pairs = load_pairs()
        _, us = load_us101()
        synth = Simulator(load_synthetic(1)) if with_synthetic else None
        _VAL[with_synthetic] = Validation(Simulator(pairs), Simulator(us), synth)
    return _VAL[with_synthetic]


_SELECT: dict[str, Any] = {}


def selection_score(method: Any, rates_weight: float = 0.0, synthetic_weight: float = 0.0) -> dict[str, float]:
    """The checkpoint-selection score on the held-out selection split (lower is better).

    ``score_rmse`` is the sum over both roads of the position RMSE relative to constant velocity's on the same
    instances: US-101 at 5 s with every vehicle controlled (30 windows) and I-80 car following at 20 s. ``score`` adds
    ``rates_weight`` times the summed fractions of steps colliding and off road on both roads (0: the RMSE alone), and
    ``synthetic_weight`` times those fractions on the synthetic long road of generator seed 0 (100 agents, 4 windows of
    20 s; a road only the arms with a synthetic share train on, and none of the evaluations drives).
    """
    from sb3_psgail.evaluation import BASELINES, evaluate, rmse_by_horizon
    from sb3_psgail.sim.simulator import Simulator

    if not _SELECT:
        us, pairs = selection_split()
        _SELECT["us101"], _SELECT["i80"] = Simulator(us), Simulator(pairs)

    def both(m: Any) -> dict[str, float]:
        df_us = evaluate(m, None, n_controlled="all", n_rollouts=30, horizon=50, seed=0, simulator=_SELECT["us101"])
        sim = _SELECT["i80"]
        df_i80 = evaluate(m, None, instances=i80_instances(sim, 200), horizon=200, simulator=sim)
        return {
            "us101_rmse_pos_5s": float(rmse_by_horizon(df_us, [5])["rmse_position"].iloc[0]),
            "i80_rmse_pos_20s": float(rmse_by_horizon(df_i80, [20])["rmse_position"].iloc[0]),
            "us101_collision": float(df_us["is_colliding"].mean()),
            "us101_offroad": float(df_us["is_offroad"].mean()),
            "i80_collision": float(df_i80["is_colliding"].mean()),
            "i80_offroad": float(df_i80["is_offroad"].mean()),
        }

    if "cv" not in _SELECT:
        _SELECT["cv"] = both(BASELINES["constant_velocity"]())
    got, cv = both(method), _SELECT["cv"]
    rmse = got["us101_rmse_pos_5s"] / cv["us101_rmse_pos_5s"] + got["i80_rmse_pos_20s"] / cv["i80_rmse_pos_20s"]
    rates = got["us101_collision"] + got["us101_offroad"] + got["i80_collision"] + got["i80_offroad"]
    synthetic = 0.0
    if synthetic_weight > 0:
        if "synthetic" not in _SELECT:
            _SELECT["synthetic"] = Simulator(load_synthetic(0))
        df_s = evaluate(method, None, n_controlled=100, n_rollouts=4, horizon=200, seed=0, simulator=_SELECT["synthetic"])
        got["synthetic_collision"] = float(df_s["is_colliding"].mean())
        got["synthetic_offroad"] = float(df_s["is_offroad"].mean())
        synthetic = got["synthetic_collision"] + got["synthetic_offroad"]
    return {
        **got,
        "score_rmse": rmse,
        "score": rmse + rates_weight * rates + synthetic_weight * synthetic,
        "cv_us101_rmse_pos_5s": cv["us101_rmse_pos_5s"],
        "cv_i80_rmse_pos_20s": cv["i80_rmse_pos_20s"],
    }


def evaluate_all(method: Any, name: str, with_synthetic: bool = False, synth_agents: int = 100) -> dict[str, Any]:
    """I-80 at 20 s (protocol and every-10-s starts, with per-second diagnostics), US-101 at 5 s all controlled,
    and (optionally) the synthetic long road with ``synth_agents`` controlled at 20 s."""
    from sb3_psgail.evaluation import emergent_rates, evaluate, rmse_by_horizon

    val = validation(with_synthetic)
    t0 = time.perf_counter()
    out: dict[str, Any] = {}
    df = evaluate(method, None, instances=i80_instances(val.i80, 200), horizon=200, simulator=val.i80, method=name)
    out["i80_20s"] = i80_metrics(df)
    out["i80_20s_diagnostics"] = diagnostics_per_second(df)
    df_all = evaluate(method, None, instances=i80_instances(val.i80, 200, 10.0), horizon=200, simulator=val.i80, method=name)
    out["i80_20s_every10s"] = i80_metrics(df_all)
    df_us = evaluate(method, None, n_controlled="all", n_rollouts=100, horizon=50, seed=0, simulator=val.us101, method=name)
    out["us101_5s_all"] = us101_metrics(df_us)
    if with_synthetic and val.synthetic is not None:
        df_s = evaluate(
            method, None, n_controlled=synth_agents, n_rollouts=4, horizon=200, seed=0, simulator=val.synthetic, method=name
        )
        table = rmse_by_horizon(df_s, [5, 10, 20])
        res = {f"rmse_pos_{h:g}s": float(v) for h, v in zip(table.index, table["rmse_position"], strict=True)}
        res["rmse_speed_20s"] = float(table["rmse_speed"].iloc[-1])
        res.update({k: float(v) for k, v in emergent_rates(df_s).items()})
        res["hard_accel_frac"] = float(np.mean(np.abs(df_s["accel"].to_numpy()) > 3.0))
        res["n_controlled"] = synth_agents
        res["n_rollouts"] = 4
        out[f"synthetic_20s_{synth_agents}agents"] = res
    out["eval_s"] = time.perf_counter() - t0
    return out


# ----------------------------------------------------------------------------------------------------------------------
# provenance and files
def provenance() -> dict[str, Any]:
    import stable_baselines3
    import torch

    import sb3_psgail
    from provenance import git, machine_info
    from sb3_psgail.sim import kernels

    return {
        "command": " ".join([sys.executable, *sys.argv]),
        "commit": git("rev-parse", "HEAD"),
        "dirty_files": [ln for ln in git("status", "--porcelain").splitlines() if ln],
        "machine": machine_info(),
        "versions": {
            "sb3_psgail": sb3_psgail.__version__,
            "python": platform.python_version(),
            "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__,
            "numpy": np.__version__,
        },
        "torch_threads": torch.get_num_threads(),
        "kernels": {"requested": kernels.requested_backend(), "active": kernels.active_backend()},
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (tuple, set)):
        return list(value)
    return str(value)


def add_output_args(parser: argparse.ArgumentParser, record: str) -> None:
    """``--out`` (the results folder) and ``--table-only`` (rewrite its ``table.md`` from ``record``, run nothing)."""
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--table-only", action="store_true", help=f"rewrite table.md from OUT/{record}")


def rewrite_table(args: argparse.Namespace, record: str, table: Callable[[dict[str, Any]], str]) -> bool:
    """With ``--table-only``, rewrite ``OUT/table.md`` from ``OUT/record`` and say so (True); else False."""
    if not args.table_only:
        return False
    (args.out / "table.md").write_text(table(json.loads((args.out / record).read_text())))
    return True


def write_json(path: Path, obj: Any) -> None:
    """Write atomically (a temporary file renamed over the target)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, default=json_default))
    tmp.replace(path)
