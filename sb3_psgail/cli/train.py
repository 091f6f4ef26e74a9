"""``sb3-psgail train``: build the env and the model from :class:`~sb3_psgail.cli.config.TrainArgs`, train with
checkpoints, and print the verdict on held-out scenes; ``train --resume`` continues a run exactly.

Moved out of :mod:`sb3_psgail.cli.main`, which holds the parser and the dispatch and still imports every name.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sb3_psgail.cli.config import RESUME_OVERRIDES, ConfigError, TrainArgs, build_args, dump_args, load_config_file
from sb3_psgail.cli.data_commands import _load
from sb3_psgail.cli.output_folder import check_fresh_output, check_writable, lock_output
from sb3_psgail.cli.progress import line_callback
from sb3_psgail.cli.selection import kept_record, selection_callback
from sb3_psgail.cli.training_data import training_scenes
from sb3_psgail.cli.verdict import print_next, print_verdict
from sb3_psgail.common.files import partial_path
from sb3_psgail.extras import MissingExtraError, is_available


def value_batch_size(buffer_size: int, most: int = 1000) -> int:
    """The largest value-function batch of at most ``most`` that divides the rollout, so RecurrentTRPO does not warn.

    :param buffer_size: ``n_steps * n_slots``
    :param most: the largest batch wanted
    :return: a divisor of ``buffer_size`` above ``most / 4``, else ``min(most, buffer_size)`` (tiny batches would make
        the value fit slow; RecurrentTRPO then warns about the uneven last batch)
    """
    top = min(most, buffer_size)
    return next((b for b in range(top, top // 4, -1) if buffer_size % b == 0), top)


def make_env(args: TrainArgs, scenes: Sequence[Any], agents: int, simulator: Any = None, **env_kwargs: Any) -> Any:
    """The training env: in-process (sharing ``simulator`` when given), in worker processes, or in Ray actors.

    :param env_kwargs: more :class:`~sb3_psgail.envs.DrivingVecEnv` arguments (``min_horizon``, ``controllable``,
        ``scene_weights``)
    """
    kwargs: dict[str, Any] = {"n_slots": args.n_slots, "agents_per_scene": agents, "horizon": args.horizon, "seed": args.seed}
    kwargs.update(env_kwargs)
    if args.ray:
        from sb3_psgail.envs.ray_env import make_ray_vec_env

        return make_ray_vec_env(scenes, n_workers=args.num_workers, address=args.ray_address, **kwargs)
    if args.num_workers > 1:
        from sb3_psgail.envs.subproc import SubprocDrivingVecEnv

        return SubprocDrivingVecEnv(scenes, n_workers=args.num_workers, **kwargs)
    from sb3_psgail.envs import DrivingVecEnv

    return DrivingVecEnv(scenes, simulator=simulator, **kwargs)


#: ``prime_steps`` of the training env (``make_env`` keeps DrivingVecEnv's default)
ENV_PRIME_STEPS = 5


class TrainingInterrupted(Exception):
    """SIGINT or SIGTERM stopped ``train``; ``saved`` is the checkpoint written, if any."""

    def __init__(self, signum: int, message: str) -> None:
        super().__init__(message)
        self.signum = signum


class _SignalGuard:
    """SIGINT/SIGTERM during ``train``: before training starts, stop at once (nothing to save); once it runs, ask
    the checkpoint callback to stop at the next step, so the run ends with a checkpoint; a second signal quits."""

    def __init__(self, verbose: int) -> None:
        self.verbose = verbose
        self.signum: int | None = None
        self.on_signal: Any = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> _SignalGuard:
        if threading.current_thread() is threading.main_thread():  # signal handlers can only be set there
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _handle(self, signum: int, frame: Any) -> None:
        name = signal.Signals(signum).name
        if self.signum is not None or self.on_signal is None:
            raise TrainingInterrupted(signum, f"{name}: stopped before a checkpoint could be written")
        self.signum = signum
        if self.verbose:
            print(f"\n{name}: stopping at the next step to save a checkpoint (again to quit without it)", file=sys.stderr)
        self.on_signal()


def resume_args(ns: argparse.Namespace) -> tuple[TrainArgs, Path]:
    """The configuration and checkpoint of ``train --resume DIR``: the saved configuration, with only
    :data:`RESUME_OVERRIDES` and ``--output`` taken from the command line (anything else must agree with it)."""
    from sb3_psgail.adversarial.checkpoint import CONFIG_FILE, STATE_FILE, find_checkpoints

    given = build_args(TrainArgs, ns)
    where = Path(ns.resume)
    if (where / STATE_FILE).is_file():
        ckpt = where
        run_dir = where.parent.parent if where.parent.name == "checkpoints" else where.parent
    else:
        found = find_checkpoints(where / "checkpoints")
        if not found:
            raise ConfigError(
                f"--resume {where}: no checkpoint in {where / 'checkpoints'} (train writes one every --checkpoint-every "
                "iterations, at the end and on SIGINT/SIGTERM)"
            )
        ckpt, run_dir = found[-1], where
    try:
        saved_values = json.loads((ckpt / CONFIG_FILE).read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--resume {where}: {ckpt / CONFIG_FILE} cannot be read ({exc})") from exc
    known = {f.name for f in dataclasses.fields(TrainArgs)}
    saved = TrainArgs(**{k: v for k, v in saved_values.items() if k in known})
    explicit = {n for n in known if getattr(ns, n, None) is not None}
    if getattr(ns, "config", None):
        explicit |= set(load_config_file(ns.config))
    for name in sorted(explicit - {"resume", "output", *RESUME_OVERRIDES}):
        if getattr(given, name) != getattr(saved, name):
            raise ConfigError(
                f"--{name.replace('_', '-')} {getattr(given, name)} differs from the checkpoint's {getattr(saved, name)}: "
                f"a resumed run keeps its configuration ({ckpt / CONFIG_FILE}); start a new run to change it"
            )
    overrides = {n: getattr(given, n) for n in explicit & set(RESUME_OVERRIDES)}
    output = given.output if "output" in explicit else str(run_dir)
    args = dataclasses.replace(saved, **overrides, output=output, resume=None)
    done = int(ckpt.name.split("_")[1]) if ckpt.name.startswith("iter_") else 0
    if args.iterations <= done:
        raise ConfigError(
            f"--resume: {ckpt} already holds {done} of --iterations {args.iterations}; pass a larger --iterations to "
            "train further"
        )
    return args, ckpt


def default_label(args: TrainArgs) -> str:
    """The name of a trained model in results: ``--label``, else the algorithm and the output folder's name."""
    if args.label:
        return args.label
    name = Path(args.output).name
    return args.algo if name in ("", args.algo) else f"{args.algo}/{name}"


def _effective_counts(args: TrainArgs, most: int) -> dict[str, int]:
    """The per-scene counts the recordings can serve (``most`` vehicles over one window), as the run uses them."""
    return {
        "agents_per_scene": min(args.agents_per_scene, most),
        "curriculum_max": min(args.curriculum_max, most),
        "finetune_agents": min(args.finetune_agents or args.curriculum_max, most),
    }


def _config_line(args: TrainArgs, counts: dict[str, int], most: int) -> str:
    """The configuration in one line, with the counts actually used (and why, when the recordings cap them)."""
    batch = args.n_slots * args.n_steps
    parts = [
        f"{args.algo}" + (f" (recipe {args.recipe})" if args.recipe else ""),
        f"{args.iterations} iterations of {batch} pairs ({args.n_slots} slots x {args.n_steps} steps)",
    ]
    if args.finetune_iterations:
        ft = args.n_slots * (args.finetune_n_steps or args.n_steps)
        parts.append(f"then {args.finetune_iterations} fine-tune iterations of {ft} pairs at gamma {args.finetune_gamma:g}")
    episodes = f"horizon {args.horizon} steps" + (
        f" (at least {args.min_horizon}, as long as the recording allows)" if args.min_horizon > 0 else ""
    )
    critic = f"{args.disc_epochs} discriminator epochs" + (
        f" over windows of {args.disc_sequence_length} pairs" + (" side by side" if args.disc_window_encoder == "flat" else "")
        if args.disc_sequence_length > 1
        else ""
    )
    parts.append(f"{episodes}, gamma {args.gamma:g}, {critic}, seed {args.seed}")
    if args.algo != "gail":
        agents = f"{counts['agents_per_scene']} agents per scene"
        if args.curriculum_increment > 0 and counts["curriculum_max"] > counts["agents_per_scene"]:
            agents += (
                f", +{args.curriculum_increment} every {args.curriculum_every} iterations up to {counts['curriculum_max']}"
            )
        if any(counts[k] < getattr(args, k) for k in ("agents_per_scene", "curriculum_max")):
            agents += f" (the recordings hold at most {most} vehicles over one window)"
        parts.append(agents)
    return "train: " + "; ".join(parts)


def _build_model(args: TrainArgs, env: Any, demos: Any, counts: dict[str, int], out: Path) -> Any:
    """A new GAIL / PSGAIL / RAIL model of the configuration."""
    from sb3_psgail.adversarial import GAIL, PSGAIL, RAIL

    batch = args.n_slots * args.n_steps
    common: dict[str, Any] = {
        "n_steps": args.n_steps,
        "gamma": args.gamma,
        "gae_lambda": args.gae_lambda,
        "target_kl": args.target_kl,
        "batch_size": value_batch_size(batch),
        "discriminator_trainer_kwargs": {"n_epochs": args.disc_epochs, "batch_size": args.disc_batch_size},
        "discriminator_sequence_length": args.disc_sequence_length,
        # only when it changes something, so that other models' zips stay as they were
        "discriminator_kwargs": {"window_encoder": args.disc_window_encoder} if args.disc_window_encoder != "gru" else None,
        "tensorboard_log": str(out / "tb") if args.tensorboard else None,
        "seed": args.seed,
        "device": args.device,
        "verbose": args.verbose,
        "preset": args.preset,
    }
    if args.algo == "gail":
        return GAIL("MlpGruPolicy", env, demos, **common)
    curriculum = None
    if args.curriculum_increment > 0 and counts["curriculum_max"] > counts["agents_per_scene"]:
        curriculum = {
            "start": None,  # the env's agents_per_scene
            "increment": args.curriculum_increment,
            "every_n_iterations": args.curriculum_every,
            "max_agents": counts["curriculum_max"],
        }
    if args.algo == "rail":
        return RAIL("MlpGruPolicy", env, demos, curriculum=curriculum, penalty_weight=args.penalty_weight, **common)
    return PSGAIL("MlpGruPolicy", env, demos, curriculum=curriculum, **common)


def _start_finetune(model: Any, args: TrainArgs, env: Any, demos: Any, counts: dict[str, int], out: Path) -> Any:
    """The model reloaded with the fine-tune's settings (gamma, steps per slot, a fixed number of agents).

    A reload, not attribute edits: ``n_steps`` sizes the rollout buffer, which only ``_setup_model`` rebuilds.
    """
    from sb3_psgail.adversarial import GAIL
    from sb3_psgail.adversarial.trainer import unwrap_driving_env

    n_steps = args.finetune_n_steps or args.n_steps
    kwargs: dict[str, Any] = {
        "gamma": args.finetune_gamma,
        "n_steps": n_steps,
        "batch_size": value_batch_size(n_steps * args.n_slots),
    }
    if not isinstance(model, GAIL):
        kwargs["curriculum"] = None
    tmp = out / ".finetune_start.zip"
    model.save(tmp)
    try:
        tuned = type(model).load(tmp, env=env, demonstrations=demos, device=args.device, **kwargs)
    finally:
        tmp.unlink(missing_ok=True)
    tuned.verbose = args.verbose
    if not isinstance(model, GAIL):
        unwrap_driving_env(env).set_agents_per_scene(counts["finetune_agents"])
    return tuned


def run_train(args: TrainArgs, checkpoint: Path | None = None) -> Path:
    """Train and save ``OUTPUT/model.zip`` with its ``config.json``; returns the model's path.

    The training and validation scenes are split before anything sees them, whether or not a verdict is printed, and
    ``config.json`` records both lists and the verdict's settings, which ``evaluate`` reuses. A checkpoint goes to
    ``OUTPUT/checkpoints/iter_<n>/`` every ``checkpoint_every`` iterations, at the end, and when SIGINT or SIGTERM
    stops the run (then :class:`TrainingInterrupted` is raised after the save).
    The output folder (with its ``checkpoints`` and ``tb`` folders) is checked to be writable first, and locked for the
    whole run (:class:`~sb3_psgail.common.files.OutputLock`).

    :param args: the configuration
    :param checkpoint: a checkpoint folder to continue from exactly (``--resume``)
    :raises ConfigError: before anything is trained, when the output folder cannot be written or another run holds it
    """
    out = Path(args.output)
    args = dataclasses.replace(args, tensorboard=_use_tensorboard(args.tensorboard))  # config.json records the outcome
    check_writable(out, bool(args.tensorboard))
    if args.ray and args.ray_address:  # before loading anything: an unreachable cluster fails in seconds
        from sb3_psgail.envs.ray_env import check_ray_address

        check_ray_address(args.ray_address)
    lock = lock_output(out)  # held to the end of the run: a second run on this folder is refused
    try:
        return _train_locked(args, out, checkpoint)
    finally:
        lock.release()


def _train_locked(args: TrainArgs, out: Path, checkpoint: Path | None) -> Path:
    """:func:`run_train` once the output folder is checked and locked."""
    from sb3_psgail.adversarial.checkpoint import MODEL_FILE, TrainingCheckpointCallback, load_checkpoint
    from sb3_psgail.experts.demonstrations import extract_demonstrations, keep_controllable
    from sb3_psgail.sim.simulator import Simulator

    if args.algo != "rail" and args.penalty_weight != 1.0:
        raise ConfigError(f"--penalty-weight {args.penalty_weight} applies to --algo rail only (got --algo {args.algo})")
    if args.disc_window_encoder != "gru" and args.disc_sequence_length == 1:
        raise ConfigError(f"--disc-window-encoder {args.disc_window_encoder} needs --disc-sequence-length > 1 (got 1)")
    if checkpoint is None:
        check_fresh_output(out)
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    with _SignalGuard(verbose=1) as guard:  # the CLI always says why it stops
        # held back before anything (demonstrations included) sees them, and the same with --eval-rollouts 0
        td = training_scenes(args, lambda data: _load(args, data))
        scenes, validation, controllable, env_kwargs = td.scenes, td.validation, td.controllable, td.env_kwargs
        selection = td.selection
        sim = Simulator(scenes)
        if env_kwargs:  # masks, weights and data-long episodes change what one window serves: the env counts it
            env = make_env(args, scenes, 1, simulator=sim, **env_kwargs)
            most = int(env.max_agents_per_scene)
        else:
            most = sim.max_window_count(args.horizon, ENV_PRIME_STEPS)  # what the recordings can serve
        counts = _effective_counts(args, most)
        print(_config_line(args, counts, most))
        print(
            f"data: {td.words}; validation: "
            + (validation.words() if validation is not None else "none (nothing held out; give --val-data for a verdict)")
        )
        if selection is not None:
            from sb3_psgail.cli.selection import words as selection_words

            print(f"selection (--keep-best {args.keep_best}): {selection_words(selection)}")
        demos = extract_demonstrations(scenes, simulator=sim)
        if controllable is not None:  # the experts are the vehicles the policy may drive
            demos = keep_controllable(demos, scenes, controllable)
        if env_kwargs:
            env.set_agents_per_scene(counts["agents_per_scene"])
        else:
            env = make_env(args, scenes, counts["agents_per_scene"], simulator=sim)
        total = args.iterations + args.finetune_iterations
        if checkpoint is not None:
            model: Any = load_checkpoint(checkpoint, env, demos, device=args.device)
            model.verbose = args.verbose
            if model.n_iterations >= total:
                raise ConfigError(
                    f"--resume: {checkpoint} already holds {model.n_iterations} iterations; pass --iterations N > "
                    f"{model.n_iterations - args.finetune_iterations} to train further"
                )
        else:
            model = _build_model(args, env, demos, counts, out)
            if args.init_from:
                from sb3_psgail.cli.training_data import init_from

                init_from(model, args.init_from, args.device)
                print(f"init: policy and discriminator weights from {args.init_from}")
        best = selection_callback(selection, args, out, fresh=checkpoint is None)
        config = {**_asdict(args), **_run_record(args, validation, scenes, counts, default_label(args), selection)}
        ckpt = TrainingCheckpointCallback(
            out / "checkpoints", args.checkpoint_every, keep=args.keep_checkpoints, config=config
        )
        guard.on_signal = ckpt.request_stop
        line_validation = validation.sampled() if hasattr(validation, "sampled") else validation
        lines = line_callback(args.log_every, line_validation, min(args.horizon, args.eval_horizon), args.seed)
        phases = [(args.iterations, args.n_steps, "training")]
        if args.finetune_iterations:
            phases.append((total, args.finetune_n_steps or args.n_steps, "fine-tune"))
        first = checkpoint is None
        for end, n_steps, name in phases:
            if model.n_iterations >= end or ckpt.stop_requested:
                continue
            if name == "fine-tune" and model.n_iterations == args.iterations:  # at the phase boundary, once
                model = _start_finetune(model, args, env, demos, counts, out)
            print(f"{name}: iterations {model.n_iterations + 1} to {end} of {total}")
            callbacks = [ckpt] + ([best] if best is not None else []) + ([lines] if lines is not None else [])
            model.learn(
                (end - model.n_iterations) * args.n_slots * n_steps,
                callback=callbacks,
                progress_bar=args.progress_bar and _has_progress_bar(),
                tb_log_name=args.algo,
                reset_num_timesteps=first,
            )
            first = False
        if ckpt.stop_requested:
            ckpt.restore_last_boundary()  # back to the start of the interrupted iteration, so the save is exact
        # the end-of-training save may already have written this iteration's checkpoint: write (and print) it once
        folder = ckpt.last_path if ckpt.last_saved == model.n_iterations and ckpt.last_path else ckpt.save()
        # the model and the configuration that describes it, each replaced atomically, the model first
        path = out / "model.zip"
        kept = Path(best.best_model_path) if best is not None and Path(best.best_model_path).is_file() else folder / MODEL_FILE
        tmp = partial_path(path)
        try:
            shutil.copyfile(kept, tmp)
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        record = _run_record(args, validation, scenes, counts, default_label(args), selection)
        if best is not None:
            record["kept"] = kept_record(best, int(model.n_iterations))
        dump_args(args, out / "config.json", extra=record)
        env.close()
    if guard.signum is not None and model.n_iterations < total:
        raise TrainingInterrupted(
            guard.signum,
            f"{signal.Signals(guard.signum).name}: stopped at iteration {model.n_iterations} of {total}; "
            f"saved {folder} and {path}; continue with 'sb3-psgail train --resume {out}'",
        )
    took = f"after {time.perf_counter() - t0:.0f} s ({time.process_time() - cpu0:.0f} s CPU in this process)"
    if best is not None and kept != folder / MODEL_FILE:
        info = kept_record(best, int(model.n_iterations))
        print(
            f"saved {path} {took}: iteration {info['iteration']} of {model.n_iterations}, kept by its selection score "
            f"{info['score']:.3f} (RMSE / constant velocity, summed over {len(best.validations)} set(s); the last "
            f"iteration scored {info['last_score']:.3f} and is in {folder})"
        )
        model = type(model).load(kept, device=args.device)
    else:
        print(f"saved {path} and its checkpoint {folder} {took}")
    if validation is not None and args.eval_rollouts > 0:
        print_verdict(model, args, validation)
    print_next(args, validation)
    return path


def _run_record(
    args: TrainArgs,
    validation: Any,
    scenes: Sequence[Any],
    counts: dict[str, int],
    label: str,
    selection: Any = None,
) -> dict[str, Any]:
    """What ``config.json`` adds to the options: the label, the split (and the selection scenes of ``--keep-best``),
    the counts used and the verdict's protocol."""
    from sb3_psgail.cli.protocol import file_names, scene_names
    from sb3_psgail.recipes import get_recipe

    record: dict[str, Any] = {
        "model_label": label,
        "counts_used": counts,
        "validation": validation.record(scenes)
        if validation is not None
        else {
            "how": "none",
            "scenes": [],
            "files": [],
            "train_scenes": scene_names(scenes),
            "train_files": file_names(scenes),
        },
        "verdict": {
            "n_rollouts": args.eval_rollouts,
            "horizon": min(args.horizon, args.eval_horizon),
            "n_controlled": "all",
            "seed": args.seed,
        },
    }
    if selection is not None:
        record["selection"] = selection.record(scenes)
    if args.recipe:
        recipe = get_recipe(args.recipe)
        record["recipe_version"] = {"name": recipe.name, "version": recipe.version}
    return record


def _asdict(args: Any) -> dict[str, Any]:
    return dataclasses.asdict(args)


def _use_tensorboard(asked: bool | None) -> bool:
    """Whether to write TensorBoard logs: as asked, or (None) when the ``tensorboard`` extra is installed.

    :param asked: ``--tensorboard`` (True), ``--no-tensorboard`` (False) or neither (None)
    :return: True to pass a ``tensorboard_log`` folder to the trainer
    """
    if asked is False:
        return False
    if is_available("tensorboard"):
        return True
    if asked:
        raise MissingExtraError("--tensorboard", "tensorboard")
    # the default: a core install trains all the same, and says how to get the logs
    print('note: no TensorBoard logs; pip install "sb3-psgail[tensorboard]" for them', file=sys.stderr)
    return False


def _has_progress_bar() -> bool:
    try:
        import rich  # noqa: F401
        import tqdm  # noqa: F401
    except ImportError:
        print("note: install tqdm and rich for a progress bar", file=sys.stderr)
        return False
    return True


def check_recipe_data(args: TrainArgs) -> None:
    """A recipe that trains on recordings needs ``--data``: say which, rather than train on the synthetic traffic."""
    if not args.recipe or args.data is not None:
        return
    from sb3_psgail.recipes import get_recipe

    recipe = get_recipe(args.recipe)
    if recipe.needs_data:
        raise ConfigError(f"recipe {recipe.name} trains on {recipe.data}: give it with --data PATH")
