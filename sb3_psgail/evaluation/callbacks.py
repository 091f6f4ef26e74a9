"""An SB3 callback that evaluates the model on validation scenes during training, against constant velocity.

A driver model that trains "fine" by its losses can still drive worse than keeping its speed (the first models of this
library did): the only way to see it during training is to roll it out on held-out scenes. Every ``eval_every`` policy
iterations the callback runs :func:`~sb3_psgail.evaluation.rollout.evaluate` (deterministic, the same sampled instances
every time) and records to the model's logger, so to TensorBoard:

- ``eval/rmse_pos_<h>s``, ``eval/rmse_speed_<h>s``, ``eval/rmse_lane_offset_<h>s``, the emergent rates
  (``eval/collision_rate``, ``eval/offroad_rate``, ``eval/hard_brake_rate``) and ``eval/hard_accel_frac`` (steps with
  |accel| > 3 m/s²);
- ``eval/cv_rmse_pos_<h>s``: constant velocity on the same instances (computed once), and
  ``eval/rmse_pos_vs_cv_<h>s``, the model's position RMSE divided by it (< 1: better than keeping the speed);
- the rates in the second that ends at each horizon, ``eval/collision_rate_<h>s``, ``eval/offroad_rate_<h>s``,
  ``eval/hard_brake_rate_<h>s``, ``eval/hard_accel_rate_<h>s``, and the mean signed speed error there,
  ``eval/speed_error_mean_<h>s`` (model - log), from :func:`~sb3_psgail.evaluation.metrics.rates_over_time`.

For 20 s car following on leader-follower pairs (the I-80 pairs), use ``protocol="car_following"``,
``horizon=200`` and ``horizons_s=(5, 10, 20)``: every evaluation drives each pair's follower, as
:func:`~sb3_psgail.evaluation.long_horizon.evaluate_car_following` does.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_psgail.common.files import atomic_write_text
from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.evaluation.baselines import ConstantVelocityDriver
from sb3_psgail.evaluation.long_horizon import car_following_instances
from sb3_psgail.evaluation.metrics import OVER_TIME_RATES, logger_summary, rates_over_time
from sb3_psgail.evaluation.rollout import NControlled, evaluate
from sb3_psgail.common.observation_config import model_observation_config
from sb3_psgail.sim.simulator import InstanceSpec, Simulator


class _EveryNIterations(BaseCallback):
    """Calls :meth:`evaluate_now` every ``eval_every`` policy iterations and once at the end of training."""

    eval_every: int
    _n_rollouts_done: int

    def evaluate_now(self) -> object:
        raise NotImplementedError

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        # the policy here is the one the previous update produced
        if self._n_rollouts_done > 0 and self._n_rollouts_done % self.eval_every == 0:
            self.evaluate_now()

    def _on_rollout_end(self) -> None:
        self._n_rollouts_done += 1

    def _on_training_end(self) -> None:
        self.evaluate_now()
        self.logger.dump(self.num_timesteps)


class ValidationEvalCallback(_EveryNIterations):
    """Evaluate on validation scenes every ``eval_every`` iterations and at the end of training (see module docstring).

    :param scenes: validation recordings (never the training ones)
    :param eval_every: policy iterations between evaluations (one iteration = one rollout + one update)
    :param n_rollouts: sampled instances per evaluation (the same instances every time)
    :param n_controlled: vehicles controlled per instance, or ``"all"``
    :param horizon: steps per rollout (10 Hz)
    :param prime_steps: logged frames before each start
    :param seed: seed of the sampled instances
    :param horizons_s: RMSE horizons to log. Units: s
    :param best_model_save_path: if given, the model is saved there (``best_model.zip``, atomically for the
        adversarial trainers) whenever the position RMSE at the last horizon improves
    :param verbose: 1 prints one line per evaluation
    :param protocol: ``"sampled"`` (``n_rollouts`` sampled instances of ``n_controlled`` vehicles) or
        ``"car_following"`` (one instance per leader-follower recording, its follower controlled from 0.5 s after its
        first frame for ``horizon`` steps; ``n_rollouts`` and ``n_controlled`` are unused)
    :param log_prefix: the logger section of the recorded values (``eval/...`` by default), so that several
        validation sets can be logged side by side
    """

    def __init__(
        self,
        scenes: Sequence[Scene],
        eval_every: int = 10,
        n_rollouts: int = 20,
        n_controlled: NControlled = "all",
        horizon: int = 40,
        prime_steps: int = 5,
        seed: int = 0,
        horizons_s: Sequence[float] = (1, 2, 3, 4),
        best_model_save_path: str | os.PathLike[str] | None = None,
        verbose: int = 0,
        protocol: str = "sampled",
        log_prefix: str = "eval",
    ) -> None:
        super().__init__(verbose)
        if not log_prefix or "/" in log_prefix:
            raise ValueError(f"log_prefix must be a non-empty name without '/', got {log_prefix!r}")
        if eval_every < 1 or n_rollouts < 1 or horizon < 1:
            raise ValueError(f"eval_every, n_rollouts and horizon must be >= 1, got {eval_every}, {n_rollouts} and {horizon}")
        if not scenes:
            raise ValueError("ValidationEvalCallback needs at least one validation scene")
        if protocol not in ("sampled", "car_following"):
            raise ValueError(f"protocol must be 'sampled' or 'car_following', got {protocol!r}")
        dt = float(scenes[0].dt)
        too_long = [h for h in horizons_s if h > horizon * dt + 1e-9]
        if too_long:
            raise ValueError(f"horizons_s {too_long} are beyond the horizon of {horizon} steps ({horizon * dt:g} s)")
        self.scenes = list(scenes)
        self.eval_every = eval_every
        self.n_rollouts = n_rollouts
        self.n_controlled = n_controlled
        self.horizon = horizon
        self.prime_steps = prime_steps
        self.seed = seed
        self.horizons_s = tuple(horizons_s)
        self.best_model_save_path = best_model_save_path
        self.protocol = protocol
        self.log_prefix = log_prefix
        self._instances: list[InstanceSpec] | None = None
        self.history: list[dict[str, float]] = []
        self.best_rmse = np.inf
        self._simulator: Simulator | None = None
        self._baseline: dict[str, float] = {}
        self._n_rollouts_done = 0

    def _evaluate(self, method: Any) -> dict[str, float]:
        assert self._simulator is not None
        df = evaluate(
            method,
            None,
            simulator=self._simulator,
            n_controlled=self.n_controlled,
            n_rollouts=self.n_rollouts,
            horizon=self.horizon,
            prime_steps=self.prime_steps,
            seed=self.seed,
            deterministic=True,
            instances=self._instances,
        )
        out = logger_summary(df, self.horizons_s)
        out["eval/hard_accel_frac"] = float(np.mean(np.abs(df["accel"].to_numpy()) > 3.0))
        over = rates_over_time(df).set_index("time_s")
        for h in self.horizons_s:  # the second that ends at each horizon (whole-second horizons only)
            if float(h) in over.index:
                row = over.loc[float(h)]
                for rate in (*OVER_TIME_RATES, "speed_error_mean"):
                    out[f"eval/{rate}_{h:g}s"] = float(row[rate])
        return out

    def _init_callback(self) -> None:
        # the validation features are computed as the model's training features are
        self._simulator = Simulator(self.scenes, observation_config=model_observation_config(self.model))
        if self.protocol == "car_following":
            self._instances = car_following_instances(self._simulator, self.horizon, start_delay=self.prime_steps)
        cv = self._evaluate(ConstantVelocityDriver())
        self._baseline = {k.replace("eval/rmse_pos", "eval/cv_rmse_pos"): v for k, v in cv.items() if "rmse_pos" in k}

    def evaluate_now(self) -> dict[str, float]:
        """Evaluate the current policy, record it to the logger and the history, and save it if it is the best.

        :return: the recorded values (``eval/...``, or under ``log_prefix``)
        """
        values = {**self._evaluate(self.model), **self._baseline}
        for key, cv in self._baseline.items():
            model_key = key.replace("eval/cv_rmse_pos", "eval/rmse_pos")
            if model_key in values and cv > 0:
                values[key.replace("eval/cv_rmse_pos", "eval/rmse_pos_vs_cv")] = values[model_key] / cv
        recorded = {f"{self.log_prefix}/{k[len('eval/') :]}": v for k, v in values.items()}
        for key, value in recorded.items():
            self.logger.record(key, value)
        self.history.append({"num_timesteps": float(self.num_timesteps), **recorded})
        rmse_keys = [k for k in values if k.startswith("eval/rmse_pos_") and k.endswith("s") and "_vs_" not in k]
        last = max(rmse_keys, key=lambda k: float(k[len("eval/rmse_pos_") : -1])) if rmse_keys else None
        if last is not None:
            if self.verbose >= 1:
                print(
                    f"eval at {self.num_timesteps} steps: {last[5:]} {values[last]:.2f} m (constant velocity "
                    f"{self._baseline.get(last.replace('rmse_pos', 'cv_rmse_pos'), float('nan')):.2f} m)"
                )
            if values[last] < self.best_rmse:
                self.best_rmse = values[last]
                if self.best_model_save_path is not None:
                    os.makedirs(self.best_model_save_path, exist_ok=True)
                    self.model.save(os.path.join(self.best_model_save_path, "best_model"))
        return recorded


class BestCheckpointCallback(_EveryNIterations):
    """Keep the checkpoint that drives best on several validation sets at once, each judged against constant velocity.

    Every ``eval_every`` policy iterations (and at the end of training) each validation callback evaluates the current
    policy; the score is the sum, over the sets, of the position RMSE at each set's last horizon divided by constant
    velocity's on the same instances (``rmse_pos_vs_cv``): 2.0 means "as good as keeping the speed" on two sets. A
    better score saves the model to ``save_path/best_model.zip``, as SB3's ``EvalCallback`` does with its best model.
    Use scenes held out of training for this selection and other scenes for the final verdict: the selected
    checkpoint's score on the sets it was chosen by is biased low.

    After every evaluation the scores so far are written to ``save_path/selection.json`` (atomically), as SB3's
    ``EvalCallback`` writes ``evaluations.npz``; with ``resume=True`` a callback whose ``save_path`` already holds a
    record and its model starts from that record's best score, so that a resumed run keeps the better of the two.

    :param validations: name -> a :class:`ValidationEvalCallback` over that set; the callbacks are driven by this one
        (their own ``eval_every`` and ``best_model_save_path`` are not used), and log under their own ``log_prefix``
    :param save_path: folder of ``best_model.zip`` and ``selection.json``
    :param eval_every: policy iterations between evaluations
    :param verbose: 1 prints one line per evaluation
    :param resume: start from the record in ``save_path``, when there is one
    """

    def __init__(
        self,
        validations: dict[str, ValidationEvalCallback],
        save_path: str | os.PathLike[str],
        eval_every: int = 10,
        verbose: int = 0,
        resume: bool = False,
    ) -> None:
        super().__init__(verbose)
        if not validations:
            raise ValueError("BestCheckpointCallback needs at least one validation callback")
        if eval_every < 1:
            raise ValueError(f"eval_every must be >= 1, got {eval_every}")
        prefixes = [cb.log_prefix for cb in validations.values()]
        if len(set(prefixes)) != len(prefixes):
            raise ValueError(f"the validation callbacks need distinct log_prefix values, got {prefixes}")
        self.validations = dict(validations)
        self.save_path = save_path
        self.eval_every = eval_every
        self.best_score = np.inf
        self.best_num_timesteps: int | None = None
        self.history: list[dict[str, float]] = []
        self._n_rollouts_done = 0
        record = read_selection_record(save_path) if resume else None
        if record is not None:
            self.best_score = float(record["best_score"])
            self.best_num_timesteps = record["best_num_timesteps"]
            self.history = list(record["history"])

    @property
    def best_model_path(self) -> str:
        """Where the best model is saved."""
        return os.path.join(self.save_path, BEST_MODEL_FILE)

    @property
    def best_iteration(self) -> int | None:
        """The policy iteration of the best model (None before the first evaluation or for models without
        ``n_iterations``)."""
        kept = [h for h in self.history if h["kept"]]
        return int(kept[-1]["iteration"]) if kept and "iteration" in kept[-1] else None

    def _init_callback(self) -> None:
        for cb in self.validations.values():
            cb.init_callback(self.model)

    def evaluate_now(self) -> float:
        """Evaluate on every validation set, record the score and save the model if it is the best so far.

        :return: the score (lower is better)
        """
        parts: dict[str, float] = {}
        for name, cb in self.validations.items():
            values = cb.evaluate_now()
            last = max(cb.horizons_s)
            parts[name] = float(values[f"{cb.log_prefix}/rmse_pos_vs_cv_{last:g}s"])
        score = float(sum(parts.values()))
        self.logger.record("select/score", score)
        kept = score < self.best_score
        if kept:
            self.best_score = score
            self.best_num_timesteps = int(self.num_timesteps)
            os.makedirs(self.save_path, exist_ok=True)
            self.model.save(self.best_model_path)
        iteration = getattr(self.model, "n_iterations", None)
        self.history.append(
            {
                "num_timesteps": float(self.num_timesteps),
                **({"iteration": float(iteration)} if iteration is not None else {}),
                "score": score,
                "kept": float(kept),
                **parts,
            }
        )
        self._write_record()
        if self.verbose >= 1:
            detail = ", ".join(f"{k} {v:.2f}" for k, v in parts.items())
            print(f"selection at {self.num_timesteps} steps: score {score:.2f} ({detail}){' kept' if kept else ''}")
        return score

    def _write_record(self) -> None:
        record = {
            "best_score": self.best_score,
            "best_num_timesteps": self.best_num_timesteps,
            "best_iteration": self.best_iteration,
            "sets": list(self.validations),
            "history": self.history,
        }
        os.makedirs(self.save_path, exist_ok=True)
        atomic_write_text(os.path.join(self.save_path, SELECTION_RECORD_FILE), json.dumps(record, indent=2))


#: file names of :class:`BestCheckpointCallback` in its ``save_path``
BEST_MODEL_FILE = "best_model.zip"
SELECTION_RECORD_FILE = "selection.json"


def read_selection_record(save_path: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The record a :class:`BestCheckpointCallback` wrote in ``save_path`` (None when it or its model is missing).

    :raises ValueError: the record cannot be read, naming the file
    """
    path = os.path.join(save_path, SELECTION_RECORD_FILE)
    if not os.path.isfile(path) or not os.path.isfile(os.path.join(save_path, BEST_MODEL_FILE)):
        return None
    try:
        with open(path, encoding="utf-8") as f:
            record = json.load(f)
        float(record["best_score"]), list(record["history"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not a selection record of BestCheckpointCallback ({type(exc).__name__}: {exc})") from exc
    return dict(record)
