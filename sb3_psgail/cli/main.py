"""The ``sb3-psgail`` command: train, evaluate, plot, render and inspect data.

``sb3-psgail train`` with no ``--data`` trains PS-GAIL on the embedded synthetic traffic and finishes in minutes;
``sb3-psgail <command> --help`` explains every option. Options may also come from ``--config file.yaml|.toml``.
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

import numpy as np

from sb3_psgail.data.errors import DataError
from sb3_psgail.cli.config import (
    RESUME_OVERRIDES,
    ConfigError,
    DataArgs,
    EvaluateArgs,
    PlotArgs,
    RenderArgs,
    TrainArgs,
    add_arguments,
    build_args,
    dump_args,
    load_config_file,
)

COMMANDS: dict[str, type] = {
    "train": TrainArgs,
    "evaluate": EvaluateArgs,
    "plot": PlotArgs,
    "render": RenderArgs,
    "data": DataArgs,
}


def load_data(path: str | None, smoothing_time: float = 0.5) -> list[Any]:
    """Scenes of a path, or the embedded synthetic traffic when ``path`` is None."""
    if path is None:
        from sb3_psgail.data.synthetic import synthetic_scenes

        return list(synthetic_scenes())
    from sb3_psgail.data.loading import load_scenes

    return list(load_scenes(path, smoothing_time=smoothing_time))


def make_env(args: TrainArgs, scenes: Sequence[Any], agents: int) -> Any:
    """The training env: in-process, in worker processes, or in Ray actors."""
    kwargs: dict[str, Any] = {"n_slots": args.n_slots, "agents_per_scene": agents, "horizon": args.horizon, "seed": args.seed}
    if args.ray:
        from sb3_psgail.envs.ray_env import make_ray_vec_env

        return make_ray_vec_env(scenes, n_workers=args.num_workers, address=args.ray_address, **kwargs)
    if args.num_workers > 1:
        from sb3_psgail.envs.subproc import SubprocDrivingVecEnv

        return SubprocDrivingVecEnv(scenes, n_workers=args.num_workers, **kwargs)
    from sb3_psgail.envs import DrivingVecEnv

    return DrivingVecEnv(scenes, **kwargs)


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


def _check_fresh_output(out: Path) -> None:
    """Refuse to start over the checkpoints of an unfinished run; clear those of a finished one."""
    from sb3_psgail.common.checkpoint import CONFIG_FILE, find_checkpoints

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
    from sb3_psgail.common.checkpoint import CONFIG_FILE, STATE_FILE, find_checkpoints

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
    SIGINT or SIGTERM stops the run (then :class:`TrainingInterrupted` is raised after the save).

    :param args: the configuration
    :param checkpoint: a checkpoint folder to continue from exactly (``--resume``)
    """
    from sb3_psgail.adversarial import GAIL, PSGAIL
    from sb3_psgail.common.checkpoint import MODEL_FILE, CheckpointCallback, load_checkpoint
    from sb3_psgail.data.demonstrations import extract_demonstrations
    from sb3_psgail.envs import DrivingVecEnv

    out = Path(args.output)
    if checkpoint is None:
        _check_fresh_output(out)
    if args.verbose:
        print(f"sb3-psgail train: {json.dumps(_asdict(args))}")
    t0 = time.perf_counter()
    with _SignalGuard(args.verbose) as guard:
        scenes = load_data(args.data, args.smoothing_time)
        probe = DrivingVecEnv(scenes, n_slots=1, horizon=args.horizon)  # what the recordings can serve
        most = probe.max_agents_per_scene
        agents = min(args.agents_per_scene, most)
        top = min(args.curriculum_max, most)
        if args.verbose and (agents < args.agents_per_scene or top < args.curriculum_max):
            print(
                f"note: the recordings have at most {most} vehicles present over a {args.horizon}-step window; "
                f"using agents_per_scene={agents}, curriculum_max={top}"
            )
        demos = extract_demonstrations(scenes, simulator=probe.sim)
        env = make_env(args, scenes, agents)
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
                "batch_size": min(1000, batch),
                "critic_trainer_kwargs": {"n_epochs": args.critic_epochs, "batch_size": args.critic_batch_size},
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
                        "start": agents,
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
        ckpt = CheckpointCallback(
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
        tmp = out / ".model.zip.partial"
        shutil.copyfile(folder / MODEL_FILE, tmp)
        os.replace(tmp, path)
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
    return path


def run_data(args: DataArgs) -> None:
    """Inspect, cache or extract demonstrations from recordings."""
    from sb3_psgail.data.demonstrations import extract_demonstrations, stack_demonstrations

    scenes = load_data(args.path, args.smoothing_time)
    if args.action == "inspect":
        print(f"{'scene':40s} {'vehicles':>8s} {'frames':>7s} {'seconds':>8s} {'lanes':>6s} {'max present':>11s}")
        for s in scenes:
            print(
                f"{s.scene_id[:40]:40s} {s.num_vehicles:8d} {s.num_frames:7d} {s.num_frames * s.dt:8.1f} "
                f"{s.roadway.num_lanes:6d} {int(s.present.sum(axis=0).max()):11d}"
            )
    elif args.action == "cache":
        print(f"loaded and cached {len(scenes)} scenes")
    else:
        demos, report = extract_demonstrations(scenes, return_report=True)
        obs, acts = stack_demonstrations(demos)
        out = Path(args.output or "demos.npz")
        np.savez_compressed(out, observations=obs, actions=acts)
        print(f"wrote {len(obs)} pairs of {len(demos)} vehicles to {out}; {json.dumps(report.as_dict())}")


def run_evaluate(args: EvaluateArgs) -> None:
    from sb3_psgail.cli.evaluation import evaluate_command

    evaluate_command(args, load_data(args.data, args.smoothing_time))


def run_plot(args: PlotArgs) -> None:
    from sb3_psgail.cli.evaluation import plot_command

    plot_command(args)


def run_render(args: RenderArgs) -> None:
    from sb3_psgail.cli.evaluation import render_command

    render_command(args, load_data(args.data))


RUNNERS = {"train": run_train, "evaluate": run_evaluate, "plot": run_plot, "render": run_render, "data": run_data}


def _asdict(args: Any) -> dict[str, Any]:
    import dataclasses

    return dataclasses.asdict(args)


def _has_progress_bar() -> bool:
    try:
        import rich  # noqa: F401
        import tqdm  # noqa: F401
    except ImportError:
        print("note: install tqdm and rich for a progress bar", file=sys.stderr)
        return False
    return True


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sb3-psgail",
        description="PS-GAIL / GAIL driver models on NGSIM-style recordings. With no --data, every command uses the "
        "embedded synthetic highway traffic.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, cls in COMMANDS.items():
        p = sub.add_parser(name, help=(cls.__doc__ or "").strip().splitlines()[0], description=cls.__doc__)
        add_arguments(p, cls)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``sb3-psgail`` console script."""
    parser = build_parser()
    ns = parser.parse_args(argv)
    try:
        if ns.command == "train" and ns.resume:
            train_args, checkpoint = resume_args(ns)
            run_train(train_args, checkpoint)
            return 0
        args: Any = build_args(COMMANDS[ns.command], ns)
        RUNNERS[ns.command](args)  # type: ignore[operator]
    except (ConfigError, DataError) as exc:
        print(f"sb3-psgail {ns.command}: error: {exc}", file=sys.stderr)
        return 2
    except TrainingInterrupted as exc:
        print(f"sb3-psgail train: {exc}", file=sys.stderr)
        return 128 + exc.signum
    return 0


if __name__ == "__main__":
    sys.exit(main())
