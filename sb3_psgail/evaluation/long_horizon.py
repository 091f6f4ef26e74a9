"""Long-horizon protocols: 20 s car following on leader-follower pairs, and RMSE and rates against the number of
controlled agents at one horizon (the paper's Fig. 3 design).

**Car following** (:func:`evaluate_car_following`). Each scene is a recorded pair: a follower and the leader ahead of
it in its lane (as the NGSIM I-80 pairs are). The follower is controlled from ``start_delay_s`` after its first
logged frame, the leader (and any other vehicle) replays the log, for ``horizon_s``; the policy acts
deterministically. :func:`car_following_summary` gives the standard table: position RMSE at 5 / 10 / 20 s, speed RMSE
at 20 s, the fractions of steps colliding and off the road over the whole horizon, and the mean signed speed error
(model - log) at 20 s.

**Agents sweep** (:func:`n_controlled_sweep`). On long recordings (e.g. synthetic 2 km roads), instances of 1, 10, 50
and 100 controlled vehicles (the others replay) are simulated for the same horizon; each count gives the position and
speed RMSE at the horizon, the mean RMSE over the episode and the emergent rates over the horizon.

Every function returns the rows or tables of :func:`~sb3_psgail.evaluation.rollout.evaluate` and its metrics; nothing
here steps the simulator itself.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from sb3_psgail.evaluation.drivers import as_driver, driver_name
from sb3_psgail.evaluation.metrics import frame_period, mean_rmse, rmse_by_horizon, summary_scalars
from sb3_psgail.evaluation.rollout import NControlled, evaluate
from sb3_psgail.sim.simulator import InstanceSpec, Simulator

if TYPE_CHECKING:
    from sb3_psgail.datatypes.scene import Scene

__all__ = [
    "CAR_FOLLOWING_HORIZONS_S",
    "car_following_instances",
    "car_following_summary",
    "evaluate_car_following",
    "find_follower",
    "n_controlled_sweep",
]

#: Horizons of the car-following table. Units: s
CAR_FOLLOWING_HORIZONS_S: tuple[float, ...] = (5.0, 10.0, 20.0)


def find_follower(scene: Scene) -> int:
    """The follower of a two-vehicle recording: the vehicle behind the other, along its own heading, at their first
    common frame.

    :param scene: a recording of exactly two vehicles that are present together at some frame
    :return: the follower's vehicle index (row of the scene's arrays)
    :raises ValueError: for another number of vehicles, or two that never share a frame
    """
    if scene.num_vehicles != 2:
        raise ValueError(
            f"scene {scene.scene_id!r} has {scene.num_vehicles} vehicles; car following needs a leader-follower pair "
            "(or pass followers= to name the follower of each scene)"
        )
    both = np.flatnonzero(scene.present.all(axis=0))
    if len(both) == 0:
        raise ValueError(f"scene {scene.scene_id!r}: its two vehicles are never present at the same frame")
    f = int(both[0])
    ahead = [
        float((scene.x[1 - v, f] - scene.x[v, f]) * np.cos(scene.heading[v, f]))
        + float((scene.y[1 - v, f] - scene.y[v, f]) * np.sin(scene.heading[v, f]))
        for v in (0, 1)
    ]  # how far the other vehicle is ahead of each one
    return 0 if ahead[0] > ahead[1] else 1


def car_following_instances(
    simulator: Simulator,
    horizon: int,
    start_delay: int = 5,
    followers: Sequence[int] | Mapping[str, int] | None = None,
    min_horizon: int | None = None,
) -> list[InstanceSpec]:
    """One instance per recording: its follower controlled from ``start_delay`` frames after its first frame.

    :param simulator: the simulator over the pair recordings
    :param horizon: steps per instance
    :param start_delay: frames between the follower's first logged frame and the start of control (>= 2: the
        simulator primes the speed and heading history from the two frames before the start)
    :param followers: the follower's vehicle *id* per scene (a sequence in scene order, or scene id -> vehicle id);
        None finds it with :func:`find_follower`
    :param min_horizon: accept recordings that end before ``horizon`` steps and run their instance as long as the
        follower stays in the log, if that is at least this many steps (None: every instance has ``horizon`` steps)
    :return: the instances, in scene order
    :raises ValueError: for a recording too short for the horizon (naming it), a follower id not in its scene, or a
        bad ``start_delay``
    """
    if start_delay < 2:
        raise ValueError(f"start_delay must be >= 2 frames (the history of the first step), got {start_delay}")
    if horizon < 1 or (min_horizon is not None and not 1 <= min_horizon <= horizon):
        raise ValueError(f"need horizon >= 1 and 1 <= min_horizon <= horizon, got {horizon} and {min_horizon}")
    scenes = simulator.scenes
    if followers is not None and not isinstance(followers, Mapping) and len(followers) != len(scenes):
        raise ValueError(f"followers has {len(followers)} entries for {len(scenes)} scenes")
    specs, short = [], []
    for k, scene in enumerate(scenes):  # once per recording
        if followers is None:
            v = find_follower(scene)
        else:
            vid = followers[scene.scene_id] if isinstance(followers, Mapping) else followers[k]
            hit = np.flatnonzero(scene.vehicle_ids == vid)
            if len(hit) == 0:
                raise ValueError(f"scene {scene.scene_id!r} has no vehicle id {vid} (ids: {scene.vehicle_ids.tolist()})")
            v = int(hit[0])
        present = scene.present[v]
        first = int(np.argmax(present))
        start = first + start_delay
        # the follower's contiguous presence from its first frame bounds the instance
        gone = np.flatnonzero(~present[first:])
        end = first + (int(gone[0]) if len(gone) else len(present) - first) - 1  # last frame present
        steps = min(horizon, end - start)
        if steps < (horizon if min_horizon is None else min_horizon):
            short.append(f"{scene.scene_id} ({steps * simulator.dt:.1f} s)")
            continue
        specs.append(InstanceSpec(scene=k, start=start, controlled=np.array([v], dtype=np.int64), horizon=steps))
    if short:
        need = horizon if min_horizon is None else min_horizon
        raise ValueError(
            f"{len(short)} recording(s) give their follower fewer than {need} steps ({need * simulator.dt:g} s) after "
            f"a start {start_delay} frames into its track: {', '.join(short[:10])}{' ...' if len(short) > 10 else ''}. "
            "Drop them, or pass min_horizon to keep them at the horizons they reach."
        )
    return specs


def evaluate_car_following(
    model_or_driver: Any,
    scenes: Sequence[Scene] | None = None,
    *,
    horizon_s: float = 20.0,
    start_delay_s: float = 0.5,
    followers: Sequence[int] | Mapping[str, int] | None = None,
    min_horizon_s: float | None = None,
    simulator: Simulator | None = None,
    method: str | None = None,
    **evaluate_kwargs: Any,
) -> pd.DataFrame:
    """The car-following protocol: each recording's follower controlled, its leader replaying, deterministic.

    Example, on the I-80 pairs::

        scenes = load_scenes("shared/data/ngsim_i80_pairs", ignore_unknown=True)
        df = evaluate_car_following(PSGAIL.load("psgail_seed0.zip"), scenes)
        car_following_summary(df)  # {"rmse_pos_5s": ..., "rmse_pos_20s": ..., "collision_rate": ..., ...}

    :param model_or_driver: a model or a :class:`~sb3_psgail.evaluation.baselines.Driver`
    :param scenes: leader-follower recordings (or None with ``simulator``)
    :param horizon_s: how long the follower is controlled. Units: s
    :param start_delay_s: time from the follower's first logged frame to the start of control. Units: s
    :param followers: the follower's vehicle id per scene (see :func:`car_following_instances`; default: the rear
        vehicle of each pair)
    :param min_horizon_s: keep recordings shorter than the horizon, down to this (each then counts only at the
        horizons it reaches); None: all must last the horizon. Units: s
    :param simulator: an existing simulator over ``scenes`` to reuse
    :param method: the method's name in the results
    :param evaluate_kwargs: passed to :func:`~sb3_psgail.evaluation.rollout.evaluate` (``max_instances``, configs)
    :return: the rows of :func:`~sb3_psgail.evaluation.rollout.evaluate`, one instance per recording;
        ``attrs["evaluation"]["protocol"]`` records the protocol
    """
    for bad in ("instances", "n_controlled", "n_rollouts", "min_horizon", "deterministic"):
        if bad in evaluate_kwargs:
            raise ValueError(f"evaluate_car_following sets {bad} itself (the protocol fixes it)")
    if simulator is None:
        if not scenes:
            raise ValueError("evaluate_car_following needs scenes or a simulator")
        simulator = Simulator(
            list(scenes),
            evaluate_kwargs.pop("dynamics_config", None),
            evaluate_kwargs.pop("observation_config", None),
            evaluate_kwargs.pop("metrics_config", None),
        )
    dt = simulator.dt
    horizon = _steps(horizon_s, dt, "horizon_s")
    min_horizon = None if min_horizon_s is None else _steps(min_horizon_s, dt, "min_horizon_s")
    specs = car_following_instances(simulator, horizon, _steps(start_delay_s, dt, "start_delay_s"), followers, min_horizon)
    df = evaluate(
        model_or_driver, None, simulator=simulator, instances=specs, horizon=horizon, deterministic=True, method=method,
        **evaluate_kwargs,
    )  # fmt: skip
    df.attrs["evaluation"]["protocol"] = {
        "name": "car_following",
        "horizon_s": float(horizon_s),
        "start_delay_s": float(start_delay_s),
        "min_horizon_s": min_horizon_s,
        "n_pairs": len(specs),
    }
    return df


def _steps(seconds: float, dt: float, name: str) -> int:
    steps = round(seconds / dt)
    if steps < 1 or abs(steps * dt - seconds) > 1e-6:
        raise ValueError(f"{name}={seconds} s must be a positive whole number of {dt} s steps")
    return steps


def car_following_summary(df: pd.DataFrame, horizons_s: Sequence[float] = CAR_FOLLOWING_HORIZONS_S) -> dict[str, float]:
    """The standard car-following table of one method.

    :param df: rows of :func:`evaluate_car_following` (or of any evaluation)
    :param horizons_s: position RMSE horizons; the speed RMSE and the speed error are at the last. Units: s
    :return: ``rmse_pos_<h>s`` for each horizon, ``rmse_speed_<H>s``, ``collision_rate`` and ``offroad_rate``
        (fractions of all controlled steps over the whole horizon), ``speed_error_mean_<H>s`` (model - log at H: > 0
        is too fast), ``n_pairs`` and ``n_pairs_<H>s`` (trajectories reaching H)
    """
    if not horizons_s:
        raise ValueError("horizons_s is empty")
    last = float(horizons_s[-1])
    table = rmse_by_horizon(df, horizons_s)
    out: dict[str, float] = {f"rmse_pos_{h:g}s": float(v) for h, v in table["rmse_position"].items()}
    out[f"rmse_speed_{last:g}s"] = float(table["rmse_speed"].iloc[-1])
    rates = summary_scalars(df)
    out["collision_rate"] = rates["collision_rate"]
    out["offroad_rate"] = rates["offroad_rate"]
    at = df["step"].to_numpy() == round(last / frame_period(df))
    err = df["speed"].to_numpy(np.float64)[at] - df["logged_speed"].to_numpy(np.float64)[at]
    out[f"speed_error_mean_{last:g}s"] = float(np.nanmean(err)) if at.any() else float("nan")
    out["n_pairs"] = float(df.groupby(["rollout", "sample", "vehicle_index"]).ngroups)
    out[f"n_pairs_{last:g}s"] = float(table["n_trajectories"].iloc[-1])
    return out


def n_controlled_sweep(
    model_or_driver: Any,
    scenes: Sequence[Scene] | None = None,
    n_controlled_values: Sequence[NControlled] = (1, 10, 50, 100),
    *,
    horizon_s: float = 20.0,
    n_trajectories: int = 200,
    min_rollouts: int = 2,
    simulator: Simulator | None = None,
    method: str | None = None,
    seed: int = 0,
    **evaluate_kwargs: Any,
) -> pd.DataFrame:
    """RMSE and emergent rates at one horizon against the number of controlled vehicles (the paper's Fig. 3 design).

    Each count is evaluated on ``max(min_rollouts, ceil(n_trajectories / n))`` sampled instances, so that every count
    rests on about the same number of trajectories; the vehicles not controlled replay the log. Every method swept
    with the same simulator, counts and seed sees the same instances.

    :param model_or_driver: a model or a driver
    :param scenes: long recordings (or None with ``simulator``); each instance needs ``n`` vehicles present over
        ``horizon_s``
    :param n_controlled_values: counts to sweep (ints or ``"all"``, which counts as 1 for ``n_trajectories``)
    :param horizon_s: the horizon. Units: s
    :param n_trajectories: about how many controlled trajectories each count should have
    :param min_rollouts: the fewest instances per count
    :param simulator: an existing simulator over ``scenes`` to reuse
    :param method: the method's name (default: the driver's)
    :param seed: the sampling seed
    :param evaluate_kwargs: passed to :func:`~sb3_psgail.evaluation.rollout.evaluate`
    :return: one row per count: ``method``, ``n_controlled`` (label), ``mean_n_controlled``, ``n_rollouts``,
        ``n_trajectories``, ``rmse_position_<H>s``, ``rmse_speed_<H>s``, ``rmse_lane_offset_<H>s``, ``mean_rmse_position``,
        then every summary rate of the registry (``collision_rate``, ``offroad_rate``, ``hard_brake_rate``,
        ``hard_accel_rate``, ...) over the horizon
    """
    if len(n_controlled_values) == 0:
        raise ValueError("n_controlled_values is empty")
    if n_trajectories < 1 or min_rollouts < 1:
        raise ValueError(f"n_trajectories and min_rollouts must be >= 1, got {n_trajectories} and {min_rollouts}")
    for bad in ("instances", "n_controlled", "n_rollouts", "horizon"):
        if bad in evaluate_kwargs:
            raise ValueError(f"n_controlled_sweep sets {bad} itself")
    if simulator is None:
        if not scenes:
            raise ValueError("n_controlled_sweep needs scenes or a simulator")
        simulator = Simulator(
            list(scenes),
            evaluate_kwargs.pop("dynamics_config", None),
            evaluate_kwargs.pop("observation_config", None),
            evaluate_kwargs.pop("metrics_config", None),
        )
    horizon = _steps(horizon_s, simulator.dt, "horizon_s")
    driver = as_driver(model_or_driver, deterministic=evaluate_kwargs.get("deterministic", True))
    name = method or driver_name(driver)
    rows = []
    for n in n_controlled_values:  # one evaluation per count
        per = 1 if n == "all" else int(n)
        n_rollouts = max(min_rollouts, -(-n_trajectories // per))
        df = evaluate(
            driver, None, simulator=simulator, n_controlled=n, n_rollouts=n_rollouts, horizon=horizon, seed=seed,
            method=name, **evaluate_kwargs,
        )  # fmt: skip
        at = rmse_by_horizon(df, [horizon_s]).iloc[0]
        rows.append(
            {
                "method": name,
                "n_controlled": str(n),
                "mean_n_controlled": float(df.groupby("rollout")["n_controlled"].first().mean()),
                "n_rollouts": n_rollouts,
                "n_trajectories": int(at["n_trajectories"]),
                **{f"rmse_{q}_{horizon_s:g}s": float(at[f"rmse_{q}"]) for q in ("position", "speed", "lane_offset")},
                "mean_rmse_position": mean_rmse(df)["rmse_position"],
                **summary_scalars(df),
            }
        )
    return pd.DataFrame(rows)
