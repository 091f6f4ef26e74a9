"""``train --keep-best N``: the checkpoint kept as ``model.zip`` is the one that drives best on selection scenes held
out of training and of the verdict (:class:`~sb3_psgail.evaluation.callbacks.BestCheckpointCallback`).

Adversarial training does not converge to its best driver and stay there: the validation RMSE of one run swings by
a third from one evaluation to the next. Keeping the best checkpoint by scenes the verdict never uses is what SB3's
``EvalCallback`` does with its best model, without judging the kept model on the scenes that chose it.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

#: folder of the kept model and its selection record (``best_model.zip``, ``selection.json``), under the output folder
BEST_DIR = "best"


def selection_parts(selection: Any) -> list[tuple[Any, str]]:
    """``(Validation, protocol)`` per selection set: one per source for sources with options, else one sampled set."""
    if getattr(selection, "how", None) == "sources":
        return [(p.validation, p.protocol) for p in selection.parts]
    return [(selection, "sampled")]


def best_checkpoint_callback(selection: Any, args: Any, out: Path) -> Any:
    """The callback of ``--keep-best``: every ``args.keep_best`` iterations and at the end of each phase, the policy is
    rolled out on each selection set (the verdict's protocol: sampled rollouts of ``--eval-horizon`` steps with every
    vehicle controlled, or car following over ``--horizon`` steps) and scored by the sum of its position RMSE relative
    to constant velocity at the last step; the best is saved to ``OUTPUT/best/best_model.zip``.

    A resumed run starts from the score recorded in ``OUTPUT/best/selection.json``, so a worse checkpoint after the
    resume does not replace the kept one; a fresh run starts from nothing (``train`` clears the folder).

    :param selection: :attr:`~sb3_psgail.cli.training_data.TrainingData.selection`
    :param args: the run's :class:`~sb3_psgail.cli.config.TrainArgs`
    :param out: the output folder
    """
    from sb3_psgail.evaluation.callbacks import BestCheckpointCallback, ValidationEvalCallback

    validations: dict[str, Any] = {}
    for k, (val, protocol) in enumerate(selection_parts(selection)):
        dt = float(val.scenes[0].dt)
        if protocol == "car_following":
            horizon = args.horizon
            cb = ValidationEvalCallback(
                val.scenes, horizon=horizon, horizons_s=(horizon * dt,), protocol="car_following", log_prefix=f"select{k}"
            )
        else:
            horizon = min(args.horizon, args.eval_horizon)
            cb = ValidationEvalCallback(
                val.scenes,
                n_rollouts=args.select_rollouts,
                horizon=horizon,
                horizons_s=(horizon * dt,),
                seed=args.seed,
                log_prefix=f"select{k}",
            )
        validations[f"{Path(str(val.data)).name or 'synthetic'} ({protocol}, {horizon * dt:g} s)"] = cb
    return BestCheckpointCallback(validations, out / BEST_DIR, eval_every=args.keep_best, resume=True)


def selection_callback(selection: Any, args: Any, out: Path, fresh: bool) -> Any:
    """The callback of ``--keep-best`` (None without selection scenes); a fresh run first clears ``OUTPUT/best``, so
    that it never keeps another run's model."""
    if selection is None:
        return None
    if fresh:
        shutil.rmtree(out / BEST_DIR, ignore_errors=True)
    return best_checkpoint_callback(selection, args, out)


def kept_record(best: Any, n_iterations: int) -> dict[str, Any]:
    """What ``config.json`` records of ``--keep-best``: the iteration kept, its score, and every selection."""
    iteration = best.best_iteration
    return {
        "iteration": n_iterations if iteration is None else iteration,
        "score": float(best.best_score),
        "last_score": float(best.history[-1]["score"]) if best.history else float("nan"),
        "of_iterations": n_iterations,
        "history": best.history,
    }


def words(selection: Any) -> str:
    """The selection scenes in words."""
    parts = selection_parts(selection)
    return "; ".join(val.words() + (" (car following)" if p == "car_following" else "") for val, p in parts)


__all__ = ["BEST_DIR", "best_checkpoint_callback", "kept_record", "selection_callback", "selection_parts", "words"]
