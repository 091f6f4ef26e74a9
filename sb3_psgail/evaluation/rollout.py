"""Rollouts of any method against the log: :func:`evaluate` returns one DataFrame row per controlled vehicle per step.

Protocol (the paper's evaluation): ``n_rollouts`` instances are sampled, each a (recording, start frame, set of controlled
vehicles); each is simulated ``n_samples`` times from the same logged start (more than once only for the realism
score, which needs a distribution per vehicle). Vehicles that are not controlled replay the log. Every instance of
a batch is stepped side by side in one simulator state, so a step of the whole batch is one vectorised update (and one
policy forward). The ``logged_*`` columns, the same vehicles in a replay of the log, are read from the simulator's
:class:`~sb3_psgail.evaluation.log_table.LogTable`, which computes each logged frame once for all evaluations.

Columns of the returned DataFrame (one row per (rollout, sample, vehicle, step), steps 1 .. horizon):

============================  ==========================================================================================
``scene_id``, ``scene_index``  the recording (its id and index in ``scenes``)
``rollout``, ``sample``       which sampled instance (0 .. n_rollouts - 1) and which simulation of it (0 .. n_samples - 1)
``start_frame``               column index of the scene at which control starts (step 0)
``vehicle_id``, ``vehicle_index``  the controlled vehicle (id in the recording, row in the scene's arrays)
``step``, ``time_s``          steps since the start and the same in seconds
``n_controlled``              vehicles controlled in the instance
``x``, ``y``, ``heading``     simulated pose (m, m, rad)
metric columns                one per name of :data:`ROLLOUT_METRICS` (see :mod:`sb3_psgail.sim.step_metrics`): ``speed``,
                              ``lane_offset``, ``accel``, ``angular_speed``, ``angular_accel``, ``is_colliding``,
                              ``is_offroad``, ``hard_brake``, ``distance_to_nearest_object``, ``time_to_collision``,
                              ``distance_to_road_edge``, then any step metric registered since
``logged_*``                  the same quantities (pose and metrics) of the same vehicle in the replay of the log, i.e.
                              what the recording shows at that frame
============================  ==========================================================================================

Every metric of :mod:`sb3_psgail.evaluation.metrics` and :mod:`sb3_psgail.evaluation.realism` is computed from
these columns.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import pandas as pd

from sb3_psgail._version import __version__
from sb3_psgail.evaluation.drivers import as_driver, driver_name, follows_log
from sb3_psgail.evaluation.log_table import LogTable, log_table, record_vehicles
from sb3_psgail.sim import dynamics
from sb3_psgail.common.observation_config import check_observation_config, model_observation_config
from sb3_psgail.sim.config import DynamicsConfig, MetricsConfig, ObservationConfig
from sb3_psgail.sim.step_metrics import VehicleObservation, observe_vehicles
from sb3_psgail.sim.simulator import InstanceSpec, Simulator

if TYPE_CHECKING:
    from sb3_psgail.datatypes.scene import Scene

__all__ = ["ID_COLUMNS", "NControlled", "evaluate", "sample_instances"]

NControlled = int | Literal["all"]

#: Identity columns of every row.
ID_COLUMNS: tuple[str, ...] = (
    "scene_id",
    "scene_index",
    "rollout",
    "sample",
    "start_frame",
    "vehicle_id",
    "vehicle_index",
    "step",
    "time_s",
    "n_controlled",
)


def _check_n_controlled(n_controlled: Any) -> NControlled:
    if n_controlled == "all":
        return "all"
    if isinstance(n_controlled, bool) or not isinstance(n_controlled, (int, np.integer)) or n_controlled < 1:
        raise ValueError(f"n_controlled must be an integer >= 1 or 'all', got {n_controlled!r}")
    return int(n_controlled)


def sample_instances(
    simulator: Simulator,
    n_controlled: NControlled,
    n_rollouts: int,
    horizon: int,
    prime_steps: int = 5,
    rng: np.random.Generator | None = None,
    min_horizon: int | None = None,
) -> list[InstanceSpec]:
    """Sample (recording, start frame, controlled vehicles) instances, as :class:`~sb3_psgail.envs.DrivingVecEnv` does.

    A window (recording, start frame) qualifies when enough vehicles are present from ``prime_steps`` frames before the
    start to ``horizon`` frames after it. Windows are drawn uniformly without replacement, starting over once all have
    been drawn; the controlled vehicles of each are drawn without replacement among its candidates (all of them for
    ``"all"``) and sorted.

    With ``min_horizon``, a window qualifies when its vehicles are present for ``min_horizon`` steps, and each instance
    runs as long as its recording keeps all its controlled vehicles present, up to ``horizon`` (its
    :attr:`~sb3_psgail.sim.simulator.InstanceSpec.horizon`): recordings shorter than ``horizon`` still count at the
    horizons they reach. With ``"all"``, the vehicle that leaves first ends the instance.

    :param simulator: the simulator over the recordings
    :param n_controlled: vehicles per instance, or ``"all"`` candidates of the window
    :param n_rollouts: number of instances
    :param horizon: steps per instance
    :param prime_steps: logged frames each controlled vehicle must have before the start (>= 2)
    :param rng: random generator (default seeded with 0)
    :param min_horizon: the fewest steps an instance may have (None: every instance has ``horizon``)
    :return: the instances
    :raises ValueError: when no window can serve ``n_controlled`` vehicles
    """
    n_controlled = _check_n_controlled(n_controlled)
    if n_rollouts < 1:
        raise ValueError(f"n_rollouts must be >= 1, got {n_rollouts}")
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    if prime_steps < 2:
        raise ValueError(f"prime_steps must be >= 2 (the temporal features need two frames), got {prime_steps}")
    if min_horizon is not None and not 1 <= min_horizon <= horizon:
        raise ValueError(f"min_horizon must be in [1, horizon={horizon}] or None, got {min_horizon}")
    rng = rng if rng is not None else np.random.default_rng(0)
    need = 1 if n_controlled == "all" else n_controlled
    window = horizon if min_horizon is None else int(min_horizon)
    win_scene: list[np.ndarray] = []
    win_start: list[np.ndarray] = []
    most = 0
    for k, counts in enumerate(simulator.window_counts(window, prime_steps)):  # once per recording
        most = max(most, int(counts.max()))
        good = np.flatnonzero(counts >= need)
        win_scene.append(np.full(len(good), k))
        win_start.append(good)
    scenes_of = np.concatenate(win_scene)
    starts_of = np.concatenate(win_start)
    if len(scenes_of) == 0:
        held = ", ".join(f"{s.scene_id} ({s.num_frames} frames)" for s in simulator.scenes[:10])
        raise ValueError(
            f"no window of {prime_steps} + {window} + 1 frames has {need} vehicle(s) present throughout (at most {most} "
            f"in any window); recordings: {held}{' ...' if len(simulator.scenes) > 10 else ''}. "
            "Use a shorter horizon, fewer controlled vehicles or other recordings."
        )
    order = np.concatenate([rng.permutation(len(scenes_of)) for _ in range(-(-n_rollouts // len(scenes_of)))])[:n_rollouts]
    specs = []
    for w in order:  # once per sampled instance
        k, start = int(scenes_of[w]), int(starts_of[w])
        cand = simulator.window_candidates(k, start, window, prime_steps)
        chosen = cand if n_controlled == "all" else np.sort(rng.choice(cand, size=n_controlled, replace=False))
        steps = horizon if min_horizon is None else _steps_present(simulator.scenes[k].present, chosen, start, horizon)
        specs.append(InstanceSpec(scene=k, start=start, controlled=np.asarray(chosen, dtype=np.int64), horizon=steps))
    return specs


def _steps_present(present: np.ndarray, vehicles: np.ndarray, start: int, horizon: int) -> int:
    """Most steps (<= horizon) after ``start`` through which every one of ``vehicles`` stays present.

    :param present: (num_vehicles, num_frames) presence of the recording
    :param vehicles: (n,) vehicle indices, all present at ``start``
    :param start: the start frame
    :param horizon: the cap
    :return: the number of steps
    """
    run = present[vehicles, start : start + horizon + 1]  # (n, <= horizon + 1) frames start .. start + horizon
    # leading run of frames where all are present, less the start frame itself
    gone = ~run.all(axis=0)
    return int(np.argmax(gone)) - 1 if gone.any() else run.shape[1] - 1


def evaluate(
    model_or_driver: Any,
    scenes: Sequence[Scene] | None = None,
    *,
    n_controlled: NControlled = 1,
    n_rollouts: int = 10,
    n_samples: int = 1,
    horizon: int = 200,
    seed: int | None = 0,
    prime_steps: int = 5,
    deterministic: bool = True,
    min_horizon: int | None = None,
    instances: Sequence[InstanceSpec] | None = None,
    simulator: Simulator | None = None,
    max_instances: int = 512,
    method: str | None = None,
    dynamics_config: DynamicsConfig | None = None,
    observation_config: ObservationConfig | None = None,
    metrics_config: MetricsConfig | None = None,
    use_log_table: bool = True,
) -> pd.DataFrame:
    """Simulate sampled instances with a model or a driver and record every controlled vehicle at every step.

    :param model_or_driver: an SB3 / sb3_psgail model (anything with ``predict(obs, state, episode_start,
        deterministic)``, recurrent or not) or a :class:`~sb3_psgail.evaluation.baselines.Driver`
    :param scenes: the recordings (may be omitted when ``simulator`` is given)
    :param n_controlled: vehicles controlled per instance, or ``"all"`` candidates of the window
    :param n_rollouts: number of sampled instances (the paper's m trajectories)
    :param n_samples: simulations of each instance from the same start (the k rollouts of the realism score; with
        ``deterministic=True`` and a deterministic driver they are identical)
    :param horizon: steps per rollout (200 = 20 s at 10 Hz in the paper)
    :param seed: seed of the sampling of instances and of the drivers' randomness
    :param prime_steps: logged frames each controlled vehicle must have before the start (as in the training env)
    :param deterministic: models act with the mode of their action distribution
    :param min_horizon: sample instances that last at least this many steps, each as long as its recording allows up
        to ``horizon`` (see :func:`sample_instances`); None: every instance lasts ``horizon`` steps. An instance has
        rows only at the steps it reaches, so the metrics at a step count the instances that reach it
    :param instances: explicit instances instead of sampled ones (each with a horizon of at most ``horizon``, its own
        number of steps; ``n_controlled``, ``n_rollouts`` and ``min_horizon`` are then ignored)
    :param simulator: an existing simulator over ``scenes`` to reuse (e.g. a ``DrivingVecEnv``'s ``sim``)
    :param max_instances: most scene instances stepped side by side in one simulator state (bounds memory; a new batch
        resets the drivers, so random drivers' draws depend on it)
    :param method: name of the method in results (default: the driver's ``name`` or the model's class name)
    :param dynamics_config: simulator settings when it is built here (ignored with ``simulator``)
    :param observation_config: simulator settings when it is built here (default: the model's, if it records them;
        settings that differ from a model's are refused, as is a ``simulator`` built with them)
    :param metrics_config: simulator settings when it is built here
    :param use_log_table: read the ``logged_*`` columns from the simulator's
        :class:`~sb3_psgail.evaluation.log_table.LogTable` (each frame computed once, then shared by every evaluation on
        the simulator); False replays the log beside every batch and observes it at each step, as before (the same
        values to the bit, several times slower)
    :return: one row per controlled vehicle per step (columns in the module docstring); ``df.attrs["evaluation"]``
        holds the configuration, the seed, the data files and the package version
    """
    if n_samples < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples}")
    if max_instances < 1:
        raise ValueError(f"max_instances must be >= 1, got {max_instances}")
    # a model observes with the settings it was trained with, or not at all
    trained_with = model_observation_config(model_or_driver)
    check_observation_config(trained_with, observation_config, "observation_config")
    sim = _simulator(scenes, simulator, dynamics_config, observation_config or trained_with, metrics_config)
    check_observation_config(trained_with, sim.observation_config, "the simulator")
    driver = as_driver(model_or_driver, deterministic=deterministic)
    seq = np.random.SeedSequence(seed)
    sample_seq, driver_seq = seq.spawn(2)
    if instances is None:
        specs = sample_instances(
            sim, n_controlled, n_rollouts, horizon, prime_steps, np.random.default_rng(sample_seq), min_horizon
        )
    else:
        specs = list(instances)
        if not specs:
            raise ValueError("instances is empty")
        bad = [i for i, s in enumerate(specs) if not 1 <= s.horizon <= horizon]
        if bad:
            raise ValueError(f"instance {bad[0]} has horizon {specs[bad[0]].horizon}, expected 1 <= horizon <= {horizon}")
    replay = follows_log(driver)
    table = log_table(sim) if use_log_table else None
    # batches as large as with one replay of the log per instance beside them (also with the table), so that the
    # drivers' random draws, which restart with each batch, are the same either way
    per_rollout = 1 if replay else n_samples + 1
    chunk = max(1, max_instances // per_rollout)
    # instances of one batch share their horizon (the simulator steps a batch in lockstep): one group per horizon, in
    # order of first appearance, so that a single horizon gives the batches it always gave
    spec_h = np.array([s.horizon for s in specs], dtype=np.int64)
    _, first = np.unique(spec_h, return_index=True)
    batches = [
        idx[lo : lo + chunk]
        for h in spec_h[np.sort(first)]
        for idx in [np.flatnonzero(spec_h == h)]
        for lo in range(0, len(idx), chunk)
    ]
    parts = [
        _run_batch(sim, driver, [specs[i] for i in idx], idx, n_samples, np.random.default_rng(child), replay, table)
        for idx, child in zip(batches, driver_seq.spawn(len(batches)), strict=True)
    ]
    columns = parts[0] if len(parts) == 1 else {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
    if len(first) > 1:  # rows back in rollout order
        order = np.argsort(columns["rollout"], kind="stable")
        columns = {name: values[order] for name, values in columns.items()}
    df = pd.DataFrame(columns, copy=False)  # the columns are this call's own arrays: no consolidating copy
    df.attrs["evaluation"] = {
        "method": method or driver_name(driver),
        "n_controlled": n_controlled if instances is None else None,
        "n_rollouts": len(specs),
        "n_samples": int(n_samples),
        "horizon": int(horizon),
        "min_horizon": None if min_horizon is None or instances is not None else int(min_horizon),
        "per_instance_horizons": len(first) > 1,
        "prime_steps": int(prime_steps),
        "seed": seed,
        "deterministic": bool(deterministic),
        "explicit_instances": instances is not None,
        "max_instances": int(max_instances),
        "dt": float(sim.dt),
        "offroad_margin": float(sim.metrics_config.offroad_margin),
        "hard_brake_accel": float(sim.metrics_config.hard_brake_accel),
        "data_files": sorted({s.source or s.scene_id for s in sim.scenes}),
        "version": __version__,
    }
    return df


def _simulator(
    scenes: Sequence[Scene] | None,
    simulator: Simulator | None,
    dynamics_config: DynamicsConfig | None,
    observation_config: ObservationConfig | None,
    metrics_config: MetricsConfig | None,
) -> Simulator:
    if simulator is None:
        if scenes is None or len(scenes) == 0:
            raise ValueError("evaluate needs scenes or a simulator")
        return Simulator(scenes, dynamics_config, observation_config, metrics_config)
    if scenes is not None and (
        len(scenes) != len(simulator.scenes) or any(a is not b for a, b in zip(scenes, simulator.scenes, strict=True))
    ):
        raise ValueError("simulator must have been built on the same scenes (or pass scenes=None)")
    return simulator


def _run_batch(
    sim: Simulator,
    driver: Any,
    specs: list[InstanceSpec],
    rollout_ids: np.ndarray,
    n_samples: int,
    rng: np.random.Generator,
    replay: bool,
    table: LogTable | None,
) -> dict[str, np.ndarray]:
    """Simulate one batch of instances, all of one horizon, and return its columns (rows: slot-major, then step).

    ``rollout_ids`` (len(specs),) numbers the instances in the results.

    With ``table`` the logged values are gathered from it; without, one replay of the log per instance is stepped
    beside the simulated ones and observed at every step (the reference path; the values are the same).
    """
    horizon = specs[0].horizon
    sizes = np.array([len(s.controlled) for s in specs])
    ref_offset = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    # slots: rollout-major, then sample, then the spec's vehicle order; each maps to a target of the log replay
    slot_rollout = np.repeat(np.arange(len(specs)), sizes * n_samples)
    slot_sample = np.concatenate([np.repeat(np.arange(n_samples), n) for n in sizes])
    slot_pos = np.concatenate([np.tile(np.arange(n), n_samples) for n in sizes])
    slot_ref = ref_offset[slot_rollout] + slot_pos
    num_slots = len(slot_ref)
    target_vehicle = np.concatenate([s.controlled for s in specs]).astype(np.int64)  # (num_targets,)
    steps = np.arange(1, horizon + 1)
    ref: dict[str, np.ndarray] = {}
    if table is not None:
        target_scene = np.repeat(np.array([s.scene for s in specs], dtype=np.int64), sizes)
        target_start = np.repeat(np.array([s.start for s in specs], dtype=np.int64), sizes)
        # (horizon, num_targets), as the replay's steps stack
        ref = table.gather(target_scene[None, :], target_vehicle[None, :], target_start[None, :] + steps[:, None])
    simulated: dict[str, np.ndarray] = ref
    if not (replay and table is not None):
        simulated, replayed = _step_batch(sim, driver, specs, n_samples, horizon, rng, replay, num_slots, table is None)
        if table is None:
            ref = replayed
            simulated = ref if replay else simulated
    cols: dict[str, np.ndarray] = {}
    scene_index = np.array([s.scene for s in specs], dtype=np.int64)[slot_rollout]
    vehicle_index = target_vehicle[slot_ref]
    scene_names = np.array([sc.scene_id for sc in sim.scenes], dtype=object)
    ids = np.concatenate([sc.vehicle_ids for sc in sim.scenes]).astype(np.int64)
    per_slot = {
        "scene_id": scene_names[scene_index],
        "scene_index": scene_index,
        "rollout": np.asarray(rollout_ids, dtype=np.int64)[slot_rollout],
        "sample": slot_sample,
        "start_frame": np.array([s.start for s in specs], dtype=np.int64)[slot_rollout],
        "vehicle_id": ids[sim.scene_offset_vehicles[scene_index] + vehicle_index],
        "vehicle_index": vehicle_index,
    }
    for name in ("scene_id", "scene_index", "rollout", "sample", "start_frame", "vehicle_id", "vehicle_index"):
        cols[name] = np.repeat(per_slot[name], horizon)
    cols["step"] = np.tile(steps, num_slots)
    cols["time_s"] = cols["step"] * sim.dt
    cols["n_controlled"] = np.repeat(sizes[slot_rollout], horizon)
    slot_cols = slot_ref if replay else np.arange(num_slots)
    for name, values in simulated.items():
        cols[name] = values[:, slot_cols].T.ravel()  # (horizon, slots) -> (slots, horizon) -> rows
    for name, values in ref.items():
        cols[f"logged_{name}"] = values[:, slot_ref].T.ravel()
    return cols


def _step_batch(
    sim: Simulator,
    driver: Any,
    specs: list[InstanceSpec],
    n_samples: int,
    horizon: int,
    rng: np.random.Generator,
    replay: bool,
    num_slots: int,
    with_log_replay: bool,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Step the batch's simulated instances (and, ``with_log_replay``, one replay of the log per instance).

    :return: ``(simulated, replayed)`` columns, each (horizon, num_slots) and (horizon, num_targets); empty dicts for
        the parts not stepped
    """
    empty = np.zeros(0, dtype=np.int64)
    ref_specs = [s._replace(controlled=empty) for s in specs] if with_log_replay else []  # every vehicle logged
    sim_specs = [] if replay else [s for s in specs for _ in range(n_samples)]
    state, res = sim.reset([*sim_specs, *ref_specs])
    target_rows = empty
    if with_log_replay:
        # flat rows of the controlled vehicles in the replay instances (instances are contiguous and ordered)
        targets = []
        for j, spec in enumerate(specs):  # once per instance, at reset
            k = len(sim_specs) + j
            lo, hi = np.searchsorted(state.inst, [k, k + 1])
            targets.append(lo + np.searchsorted(state.vid[lo:hi], spec.controlled))
        target_rows = np.concatenate(targets)
    if not replay:
        if len(state.controlled) != num_slots:
            raise RuntimeError("slot layout does not match the simulator's controlled vehicles")
        driver.reset(num_slots, rng)
    sim_steps: list[dict[str, np.ndarray]] = []
    ref_steps: list[dict[str, np.ndarray]] = []
    for _ in range(horizon):  # the time loop; each step is vectorised over every vehicle of the batch
        if replay:
            actions = np.zeros((0, 2))
        else:
            actions = np.asarray(driver.act(res.observation, state, sim), dtype=np.float64)
            if actions.shape != (num_slots, 2):
                raise ValueError(f"{driver_name(driver)}.act returned shape {actions.shape}, expected ({num_slots}, 2)")
            if not np.isfinite(actions).all():
                raise ValueError(f"{driver_name(driver)}.act returned NaN or inf actions")
        accel, turn = dynamics.denormalize_action(actions, sim.dynamics_config)
        state, res = sim.step(state, accel, turn)
        if with_log_replay:
            ref_steps.append(record_vehicles(sim, state, observe_vehicles(sim, state, target_rows)))
        if not replay:
            sim_steps.append(record_vehicles(sim, state, VehicleObservation.from_step(state, res)))
    stack = lambda steps: {name: np.stack([s[name] for s in steps]) for name in steps[0]} if steps else {}  # noqa: E731
    return stack(sim_steps), stack(ref_steps)
