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
from sb3_psgail.common.files import OutputInUseError, OutputLock, partial_path
from sb3_psgail.extras import MissingExtraError, is_available

#: every 4th scene (sorted index i with i % 4 == 3) is held back from training for the verdict, as in
#: benchmarks/realism/reproduce_paper.py
HOLD_OUT_EVERY = 4


def value_batch_size(buffer_size: int, most: int = 1000) -> int:
    """The largest value-function batch of at most ``most`` that divides the rollout, so RecurrentTRPO does not warn.

    :param buffer_size: ``n_steps * n_slots``
    :param most: the largest batch wanted
    :return: a divisor of ``buffer_size`` above ``most / 4``, else ``min(most, buffer_size)`` (tiny batches would make
        the value fit slow; RecurrentTRPO then warns about the uneven last batch)
    """
    top = min(most, buffer_size)
    return next((b for b in range(top, top // 4, -1) if buffer_size % b == 0), top)


def held_out_scenes(scenes: Sequence[Any], synthetic: bool) -> tuple[list[Any], list[Any], str]:
    """Split the scenes into training and held-out ones for the verdict at the end of ``train``.

    Several scenes: every 4th in load order (at least one) is held out. One synthetic scene: the held-out one is a
    fresh synthetic recording of the next seed. One real scene: nothing can be held out; it is used for both.

    :param scenes: the loaded scenes
    :param synthetic: whether they are the embedded synthetic traffic
    :return: ``(train, held_out, description of the held-out scenes)``
    """
    if len(scenes) >= 2:
        held = [s for i, s in enumerate(scenes) if i % HOLD_OUT_EVERY == HOLD_OUT_EVERY - 1] or [scenes[-1]]
        train = [s for s in scenes if all(s is not h for h in held)]
        return train, held, f"{len(held)} held-out scene(s) of {len(scenes)}"
    if synthetic:
        from sb3_psgail.data.synthetic import SyntheticConfig, synthetic_scenes

        return list(scenes), list(synthetic_scenes(seed=SyntheticConfig().seed + 1)), "a held-out synthetic recording"
    return list(scenes), list(scenes), "the training scene (the data has only one, so none is held out)"


def make_env(args: TrainArgs, scenes: Sequence[Any], agents: int, simulator: Any = None) -> Any:
    """The training env: in-process (sharing ``simulator`` when given), in worker processes, or in Ray actors."""
    kwargs: dict[str, Any] = {"n_slots": args.n_slots, "agents_per_scene": agents, "horizon": args.horizon, "seed": args.seed}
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


def _check_writable(out: Path, tensorboard: bool) -> None:
    """Create the output folders a run writes to and write a file in each, so that an unwritable ``--output`` stops
    the run before it trains, not at its first checkpoint.

    :param out: the output folder
    :param tensorboard: whether the run writes TensorBoard logs (under ``OUTPUT/tb``)
    :raises ConfigError: naming the folder that cannot be written and why
    """
    folders = [out, out / "checkpoints", *([out / "tb"] if tensorboard else [])]
    for folder in folders:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            probe = partial_path(folder / "write-check")
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as exc:
            reason = exc.strerror or type(exc).__name__
            where = f" ({exc.filename})" if exc.filename and Path(exc.filename) != folder else ""
            raise ConfigError(f"--output {out}: cannot write to {folder}: {reason}{where}") from exc


def _lock_output(out: Path) -> OutputLock:
    """Take the lock of the output folder, so that no other run writes there while this one does.

    :raises ConfigError: naming the run that holds it
    """
    lock = OutputLock(out)
    try:
        lock.acquire()
    except OutputInUseError as exc:
        raise ConfigError(f"--output {exc}") from exc
    except OSError as exc:
        raise ConfigError(f"--output {out}: cannot write the lock file {lock.path}: {exc.strerror or exc}") from exc
    note = lock.stale_note()
    if note:
        print(note, file=sys.stderr)
    return lock


def _check_fresh_output(out: Path) -> None:
    """Refuse to start over the checkpoints of an unfinished run; clear those of a finished one."""
    from sb3_psgail.adversarial.checkpoint import CONFIG_FILE, find_checkpoints

    found = find_checkpoints(out / "checkpoints")
    if not found:
        return
    last = found[-1]
    done = int(last.name.split("_")[1])
    try:
        total = json.loads((last / CONFIG_FILE).read_text()).get("iterations")
    except (OSError, ValueError):
        total = None
    if not isinstance(total, int) or done < total:
        raise ConfigError(
            f"{out} holds an unfinished run (iteration {done} of {total}, {last}): continue it with "
            f"'sb3-psgail train --resume {out}', or use another --output, or delete {out / 'checkpoints'} to start over"
        )
    # a finished run: its model.zip and config.json stay until this run replaces both
    shutil.rmtree(out / "checkpoints")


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


def run_train(args: TrainArgs, checkpoint: Path | None = None) -> Path:
    """Train and save ``OUTPUT/model.zip`` with its ``config.json``; returns the model's path.

    A checkpoint goes to ``OUTPUT/checkpoints/iter_<n>/`` every ``checkpoint_every`` iterations, at the end, and when
    SIGINT or SIGTERM stops the run (then :class:`TrainingInterrupted` is raised after the save). The output folder
    (with its ``checkpoints`` and ``tb`` folders) is checked to be writable first, and locked for the whole run
    (:class:`~sb3_psgail.common.files.OutputLock`).

    :param args: the configuration
    :param checkpoint: a checkpoint folder to continue from exactly (``--resume``)
    :raises ConfigError: before anything is trained, when the output folder cannot be written or another run holds it
    """
    out = Path(args.output)
    args = dataclasses.replace(args, tensorboard=_use_tensorboard(args.tensorboard))  # config.json records the outcome
    _check_writable(out, args.tensorboard)
    if args.ray and args.ray_address:  # before loading anything: an unreachable cluster fails in seconds
        from sb3_psgail.envs.ray_env import check_ray_address

        check_ray_address(args.ray_address)
    lock = _lock_output(out)  # held to the end of the run: a second run on this folder is refused
    try:
        return _train_locked(args, out, checkpoint)
    finally:
        lock.release()


def _train_locked(args: TrainArgs, out: Path, checkpoint: Path | None) -> Path:
    """:func:`run_train` once the output folder is checked and locked."""
    from sb3_psgail.adversarial import GAIL, PSGAIL
    from sb3_psgail.adversarial.checkpoint import MODEL_FILE, TrainingCheckpointCallback, load_checkpoint
    from sb3_psgail.experts.demonstrations import extract_demonstrations
    from sb3_psgail.sim.simulator import Simulator

    if checkpoint is None:
        _check_fresh_output(out)
    if args.verbose:
        print(f"sb3-psgail train: {json.dumps(_asdict(args))}")
    t0 = time.perf_counter()
    with _SignalGuard(args.verbose) as guard:
        scenes = _load(args)
        held: list[Any] = []
        if args.eval_rollouts > 0:  # hold scenes back before anything (demonstrations included) sees them
            scenes, held, held_what = held_out_scenes(scenes, synthetic=args.data is None)
        sim = Simulator(scenes)
        most = sim.max_window_count(args.horizon, ENV_PRIME_STEPS)  # what the recordings can serve
        agents = min(args.agents_per_scene, most)
        top = min(args.curriculum_max, most)
        if args.verbose and (agents < args.agents_per_scene or top < args.curriculum_max):
            print(
                f"note: the recordings have at most {most} vehicles present over a {args.horizon}-step window; "
                f"using agents_per_scene={agents}, curriculum_max={top}"
            )
        demos = extract_demonstrations(scenes, simulator=sim)
        env = make_env(args, scenes, agents, simulator=sim)
        batch = args.n_slots * args.n_steps
        if checkpoint is not None:
            model: Any = load_checkpoint(checkpoint, env, demos, device=args.device)
            if model.n_iterations >= args.iterations:
                raise ConfigError(
                    f"--resume: {checkpoint} already holds {model.n_iterations} iterations; pass --iterations N > "
                    f"{model.n_iterations} to train further"
                )
        else:
            common: dict[str, Any] = {
                "n_steps": args.n_steps,
                "gamma": args.gamma,
                "target_kl": args.target_kl,
                "batch_size": value_batch_size(batch),
                "discriminator_trainer_kwargs": {"n_epochs": args.disc_epochs, "batch_size": args.disc_batch_size},
                "tensorboard_log": str(out / "tb") if args.tensorboard else None,
                "seed": args.seed,
                "device": args.device,
                "verbose": args.verbose,
            }
            if args.algo == "gail":
                model = GAIL("MlpGruPolicy", env, demos, **common)
            else:
                curriculum = None
                if args.curriculum_increment > 0 and top > agents:
                    curriculum = {
                        "start": None,  # the env's agents_per_scene
                        "increment": args.curriculum_increment,
                        "every_n_iterations": args.curriculum_every,
                        "max_agents": top,
                    }
                model = PSGAIL("MlpGruPolicy", env, demos, curriculum=curriculum, **common)
        if args.verbose:
            print(
                f"{len(scenes)} scenes, {sum(len(d) for d in demos)} expert pairs; training {args.algo} for "
                f"{args.iterations - model.n_iterations} iterations of {batch} pairs"
            )
        config = _asdict(args)
        ckpt = TrainingCheckpointCallback(
            out / "checkpoints", args.checkpoint_every, keep=args.keep_checkpoints, config=config, verbose=args.verbose
        )
        guard.on_signal = ckpt.request_stop
        model.learn(
            args.iterations * batch - model.num_timesteps,
            callback=ckpt,
            progress_bar=args.progress_bar and _has_progress_bar(),
            tb_log_name=args.algo,
            reset_num_timesteps=checkpoint is None,
        )
        if ckpt.stop_requested:
            ckpt.restore_last_boundary()  # back to the start of the interrupted iteration, so the save is exact
        folder = ckpt.save()
        # the model and the configuration that describes it, each replaced atomically, the model first
        path = out / "model.zip"
        tmp = partial_path(path)
        try:
            shutil.copyfile(folder / MODEL_FILE, tmp)
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        dump_args(args, out / "config.json")
        env.close()
    if guard.signum is not None and model.n_iterations < args.iterations:
        raise TrainingInterrupted(
            guard.signum,
            f"{signal.Signals(guard.signum).name}: stopped at iteration {model.n_iterations} of {args.iterations}; "
            f"saved {folder} and {path}; continue with 'sb3-psgail train --resume {out}'",
        )
    if args.verbose:
        print(f"saved {path} after {time.perf_counter() - t0:.0f} s")
    if held:
        _print_verdict(model, args, held, held_what)
    if args.verbose:
        print(f"done after {time.perf_counter() - t0:.0f} s")
    return path


#: longest rollout of the verdict at the end of ``train`` (5 s keeps it short). Units: steps
VERDICT_HORIZON = 50


def _print_verdict(model: Any, args: TrainArgs, held: list[Any], held_what: str) -> None:
    """Evaluate the trained model and the baselines on the held-out scenes; print the table and the next commands."""
    from sb3_psgail.cli.evaluation_commands import compare_with_baselines
    from sb3_psgail.cli.report import print_comparison

    horizon = min(args.horizon, VERDICT_HORIZON)
    results, _ = compare_with_baselines(
        model, args.algo, held, n_controlled="all", n_rollouts=args.eval_rollouts, horizon=horizon, seed=args.seed
    )
    seconds = horizon * held[0].dt
    title = f"{args.algo} on {held_what}: {args.eval_rollouts} rollouts of {seconds:g} s, all vehicles controlled"
    print_comparison(results, title)
    out = Path(args.output)
    data = f" --data {args.data}" if args.data is not None else ""
    print("next:")
    print(f"  sb3-psgail evaluate --model {out / 'model.zip'}{data} --output {out / 'eval'}   # full evaluation, saved")
    print(f"  sb3-psgail render --model {out / 'model.zip'}{data} --output {out / 'rollout.gif'}")
    if args.tensorboard:
        print(f"  tensorboard --logdir {out / 'tb'}")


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
