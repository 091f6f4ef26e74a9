"""Seed sweeps on Ray: GAIL and PS-GAIL trained over several seeds in parallel, the results in one table.

The paper reports each model as the mean over 3 training seeds ("3 of each model"). :func:`run_seed_sweep` runs one
Ray task per (method, seed): the task builds its own :class:`~sb3_psgail.envs.vec_env.DrivingVecEnv`, extracts the
demonstrations and builds the model, trains, saves the model, and evaluates it when given an ``evaluate_fn``. The scenes
are put in the object store once and shared by the tasks. :func:`train_one` is the body of a task and runs as well
without Ray.

Each run writes ``<output_dir>/<method>_seed<seed>/model.zip`` and that run's ``progress.csv``; the table (one row per
run) is also written to ``<output_dir>/sweep_results.csv``.
"""

from __future__ import annotations

import logging
import os
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from sb3_psgail.adversarial import GAIL, PSGAIL
from sb3_psgail.extras import require

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

    from sb3_psgail.datatypes.scene import Scene

logger = logging.getLogger(__name__)

#: Methods a sweep can train, by name.
METHODS: tuple[str, ...] = ("PSGAIL", "GAIL")

#: Logger namespaces whose last values (those of the final training iteration) are recorded for each run.
FINAL_STAT_PREFIXES: tuple[str, ...] = ("disc/", "train/", "curriculum/")

#: The metrics a run reports: a callable ``evaluate_fn(model, scenes) -> {name: scalar}``.
EvaluateFn = Callable[["BaseAlgorithm", Sequence["Scene"]], Mapping[str, Any]]


def _trainer_class(method: str) -> type:
    classes: dict[str, type] = {"PSGAIL": PSGAIL, "GAIL": GAIL}
    if method not in classes:
        raise ValueError(f"unknown method {method!r}; a sweep trains one of {', '.join(METHODS)}")
    return classes[method]


def final_training_stats(model: BaseAlgorithm) -> dict[str, float]:
    """The statistics of the last training iteration (``disc/wasserstein``, ``train/value_loss``, ...).

    SB3 dumps the logger after each rollout and before ``train()``, so the values ``train()`` recorded last are still
    held by the logger when ``learn`` returns. The mean episode return of the last 100 episodes is added as
    ``rollout/ep_rew_mean`` (the env's own penalty reward, not the discriminator's).

    :param model: a model after ``learn``
    :return: metric name -> value
    """
    stats: dict[str, float] = {}
    for key, value in model.logger.name_to_value.items():
        if key.startswith(FINAL_STAT_PREFIXES) and isinstance(value, (int, float, np.number)):
            stats[key] = float(value)
    episodes = list(model.ep_info_buffer or [])
    if episodes:
        stats["rollout/ep_rew_mean"] = float(np.mean([ep["r"] for ep in episodes]))
        stats["rollout/ep_len_mean"] = float(np.mean([ep["l"] for ep in episodes]))
    return stats


def _check_metrics(metrics: Any, method: str, seed: int) -> dict[str, Any]:
    if not isinstance(metrics, Mapping):
        raise TypeError(f"evaluate_fn must return a mapping of metric name -> value, got {type(metrics).__name__}")
    out: dict[str, Any] = {}
    for key, value in metrics.items():
        if not isinstance(key, str) or not (np.isscalar(value) or value is None):
            raise TypeError(
                f"evaluate_fn returned {key!r}: {type(value).__name__} for {method} seed {seed}; "
                "metrics must be named by strings and be scalars"
            )
        out[key] = value.item() if isinstance(value, np.generic) else value
    return out


def train_one(
    method: str,
    seed: int,
    scenes: Sequence[Scene],
    *,
    total_timesteps: int,
    output_dir: str | os.PathLike,
    train_kwargs: Mapping[str, Any] | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    evaluate_fn: EvaluateFn | None = None,
    n_threads: int = 1,
) -> dict[str, Any]:
    """Train, save and evaluate one model: the work of one sweep task.

    :param method: ``"PSGAIL"`` or ``"GAIL"``
    :param seed: seed of the env sampling, the model (networks, discriminator batches) and nothing else
    :param scenes: the recordings (training env and demonstrations)
    :param total_timesteps: env steps to train for (all slots counted)
    :param output_dir: the run's folder: ``model.zip`` and ``progress.csv`` go there
    :param train_kwargs: keyword arguments of the trainer (``policy`` picks the policy, default ``"MlpGruPolicy"``;
        ``n_steps``, ``discriminator_trainer_kwargs``, ``curriculum``, ...); not ``seed``
    :param env_kwargs: keyword arguments of the DrivingVecEnv (``n_slots``, ``agents_per_scene``, ``horizon``, ...)
    :param evaluate_fn: ``evaluate_fn(model, scenes) -> {name: scalar}`` run after training, or None
    :param n_threads: torch threads (the CPUs the task was given)
    :return: one row of the sweep table: method, seed, model_path, n_iterations, num_timesteps, train_time_s, the
        final training statistics and the evaluation metrics
    """
    import torch as th
    from stable_baselines3.common.logger import configure

    from sb3_psgail.experts.demonstrations import extract_demonstrations
    from sb3_psgail.envs.vec_env import DrivingVecEnv

    kwargs = dict(train_kwargs or {})
    if "seed" in kwargs:
        raise ValueError("train_kwargs must not hold 'seed': the sweep's seed is used for the env and the model")
    policy = kwargs.pop("policy", "MlpGruPolicy")
    trainer = _trainer_class(method)
    # one task per CPU: torch must not spread over the CPUs of the other tasks
    th.set_num_threads(max(1, int(n_threads)))
    run_dir = Path(output_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    env = DrivingVecEnv(scenes, seed=seed, **dict(env_kwargs or {}))
    try:
        demonstrations = extract_demonstrations(scenes)
        model = trainer(policy, env, demonstrations, seed=seed, **kwargs)
        model.set_logger(configure(str(run_dir), ["csv"]))
        start = time.perf_counter()
        model.learn(total_timesteps)
        train_time = time.perf_counter() - start
        row: dict[str, Any] = {
            "method": method,
            "seed": seed,
            "model_path": str((run_dir / "model.zip").resolve()),
            "n_iterations": int(getattr(model, "n_iterations", 0)),
            "num_timesteps": int(model.num_timesteps),
            "train_time_s": train_time,  # Units: s
            **final_training_stats(model),
        }
        model.save(row["model_path"])
        if evaluate_fn is not None:
            row.update(_check_metrics(evaluate_fn(model, scenes), method, seed))
    finally:
        env.close()
    return row


def _resolve_scenes(scenes: Sequence[Scene] | str | os.PathLike) -> list[Scene]:
    if isinstance(scenes, (str, os.PathLike)):
        from sb3_psgail.data.loading import load_scenes

        loaded = load_scenes(scenes)
    else:
        loaded = list(scenes)
    if not loaded:
        raise ValueError(f"no scenes to train on (from {scenes!r})")
    return loaded


def run_seed_sweep(
    methods: Sequence[str] = METHODS,
    seeds: Sequence[int] = (0, 1, 2),
    scenes: Sequence[Scene] | str | os.PathLike | None = None,
    *,
    total_timesteps: int,
    train_kwargs: Mapping[str, Any] | None = None,
    method_kwargs: Mapping[str, Mapping[str, Any]] | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    output_dir: str | os.PathLike = "sweep",
    evaluate_fn: EvaluateFn | None = None,
    num_cpus: int | None = None,
    address: str | None = None,
    num_cpus_per_task: float = 1.0,
) -> pd.DataFrame:
    """Train every method over every seed, in parallel as Ray tasks, and collect one row per run.

    A run that fails is reported with a warning and its ``error`` column (the others go on); the sweep raises only
    when every run failed. Ray is started locally (``num_cpus``) or joined at ``address`` unless this process is
    already connected, and shut down at the end if the sweep started it.

    :param methods: trainer names, among :data:`METHODS`
    :param seeds: training seeds (the paper: 3 per model)
    :param scenes: the recordings, or a path for :func:`~sb3_psgail.data.loading.load_scenes` (a CommonRoad / NGSIM
        file or a folder of them), loaded once here
    :param total_timesteps: env steps per run
    :param train_kwargs: trainer keyword arguments shared by all methods (see :func:`train_one`)
    :param method_kwargs: per method name, trainer keyword arguments that override ``train_kwargs``
    :param env_kwargs: DrivingVecEnv keyword arguments (GAIL forces one agent per scene whatever is given)
    :param output_dir: where the runs' folders and ``sweep_results.csv`` are written
    :param evaluate_fn: ``evaluate_fn(model, scenes) -> {name: scalar}`` for each trained model (e.g. a summary of
        :mod:`sb3_psgail.evaluation`); must be picklable (a module-level function, or a closure, which Ray pickles by
        value); None records the final training statistics only
    :param num_cpus: CPUs of a local Ray started here (None: all)
    :param address: a running Ray cluster (``"auto"`` or ``"host:port"``)
    :param num_cpus_per_task: CPUs reserved by each run (and torch threads it uses)
    :return: one row per (method, seed), in the order given: ``method``, ``seed``, ``model_path``, ``n_iterations``,
        ``num_timesteps``, ``train_time_s``, ``error`` (None for a run that finished), then the metrics
    """
    require("ray", "run_seed_sweep")
    import ray

    from sb3_psgail.envs.ray_env import ensure_ray

    if scenes is None:
        raise ValueError("run_seed_sweep needs scenes: a list of Scene objects or a path to recordings")
    for m in methods:
        _trainer_class(m)
    runs = [(m, int(s)) for m in methods for s in seeds]
    if not runs:
        raise ValueError(f"nothing to run: methods={tuple(methods)!r}, seeds={tuple(seeds)!r}")
    if len(set(runs)) != len(runs):
        raise ValueError(f"methods {tuple(methods)!r} x seeds {tuple(seeds)!r} repeat a run (they would share a folder)")
    unknown = set(method_kwargs or {}) - set(methods)
    if unknown:
        raise ValueError(f"method_kwargs names {sorted(unknown)}, which are not among the methods {tuple(methods)!r}")
    if total_timesteps < 1:
        raise ValueError(f"total_timesteps must be >= 1, got {total_timesteps}")
    loaded = _resolve_scenes(scenes)
    out = Path(output_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    owns_ray = ensure_ray(num_cpus, address)
    try:
        remote: Any = ray.remote  # ray's stubs do not type a decorator with options over a function with arguments
        task = remote(num_cpus=num_cpus_per_task, max_retries=0)(train_one)
        scenes_ref = ray.put(loaded)  # one copy in the object store for all the runs
        refs: dict[Any, tuple[str, int]] = {}
        for method, seed in runs:
            kwargs = {**dict(train_kwargs or {}), **dict((method_kwargs or {}).get(method, {}))}
            ref = task.remote(
                method,
                seed,
                scenes_ref,
                total_timesteps=total_timesteps,
                output_dir=str(out / f"{method}_seed{seed}"),
                train_kwargs=kwargs,
                env_kwargs=dict(env_kwargs or {}),
                evaluate_fn=evaluate_fn,
                n_threads=max(1, int(num_cpus_per_task)),
            )
            refs[ref] = (method, seed)
        results = _collect(refs)
    finally:
        if owns_ray and ray.is_initialized():
            ray.shutdown()
    rows = [results[run] for run in runs]
    if all(r["error"] is not None for r in rows):
        raise RuntimeError("every run of the sweep failed; first error: " + str(rows[0]["error"]))
    table = pd.DataFrame(rows)
    front = ["method", "seed", "model_path", "n_iterations", "num_timesteps", "train_time_s", "error"]
    table = table[front + [c for c in table.columns if c not in front]]
    table.to_csv(out / "sweep_results.csv", index=False)
    return table


def _collect(refs: dict[Any, tuple[str, int]]) -> dict[tuple[str, int], dict[str, Any]]:
    """Wait for the runs as they finish; a failed run becomes a row with its error."""
    import ray

    results: dict[tuple[str, int], dict[str, Any]] = {}
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        method, seed = refs[done[0]]
        try:
            row = ray.get(done[0])
            row["error"] = None
            logger.info("sweep: %s seed %d finished (%d of %d)", method, seed, len(results) + 1, len(refs))
        except Exception as exc:  # one failed run must not lose the others: it is reported in its row and warned about
            cause = getattr(exc, "cause", None) or exc
            message = f"{type(cause).__name__}: {cause}"
            warnings.warn(f"sweep: {method} seed {seed} failed: {message}", RuntimeWarning, stacklevel=3)
            logger.warning("sweep: %s seed %d failed: %s", method, seed, message)
            row = {"method": method, "seed": seed, "model_path": None, "error": message}
        results[(method, seed)] = row
    return results


__all__ = ["FINAL_STAT_PREFIXES", "METHODS", "final_training_stats", "run_seed_sweep", "train_one"]
