"""The ``sb3-psgail`` command: train, evaluate, plot, render and inspect data.

``sb3-psgail train`` with no ``--data`` trains PS-GAIL on the embedded synthetic traffic and finishes in minutes;
``sb3-psgail <command> --help`` explains every option. Options may also come from ``--config file.yaml|.toml``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_psgail.common.extras import MissingExtraError, is_available
from sb3_psgail.cli.config import (
    DataArgs,
    EvaluateArgs,
    PlotArgs,
    RenderArgs,
    TrainArgs,
    add_arguments,
    build_args,
    dump_args,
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


def run_train(args: TrainArgs) -> Path:
    """Train and save ``OUTPUT/model.zip``; returns its path."""
    from sb3_psgail.adversarial import GAIL, PSGAIL
    from sb3_psgail.data.demonstrations import extract_demonstrations
    from sb3_psgail.envs import DrivingVecEnv

    out = Path(args.output)
    args = dataclasses.replace(args, tensorboard=_use_tensorboard(args.tensorboard))  # config.json records the outcome
    dump_args(args, out / "config.json")
    if args.verbose:
        print(f"sb3-psgail train: {json.dumps(_asdict(args))}")
    t0 = time.perf_counter()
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
    common: dict[str, Any] = {
        "n_steps": args.n_steps,
        "gamma": args.gamma,
        "target_kl": args.target_kl,
        "batch_size": min(1000, args.n_steps * args.n_slots),
        "critic_trainer_kwargs": {"n_epochs": args.critic_epochs, "batch_size": args.critic_batch_size},
        "tensorboard_log": str(out / "tb") if args.tensorboard else None,
        "seed": args.seed,
        "device": args.device,
        "verbose": args.verbose,
    }
    if args.algo == "gail":
        model: Any = GAIL("MlpGruPolicy", env, demos, **common)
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
            f"{args.iterations} iterations of {args.n_slots * args.n_steps} pairs"
        )
    model.learn(
        args.iterations * args.n_slots * args.n_steps,
        progress_bar=args.progress_bar and _has_progress_bar(),
        tb_log_name=args.algo,
    )
    path = out / "model.zip"
    model.save(path)
    env.close()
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
    args: Any = build_args(COMMANDS[ns.command], ns)
    try:
        RUNNERS[ns.command](args)  # type: ignore[operator]
    except MissingExtraError as err:
        # one line naming the extra, not a traceback: the user's install, not the code, is what needs changing
        raise SystemExit(f"sb3-psgail {ns.command}: {err}") from err
    return 0


if __name__ == "__main__":
    sys.exit(main())
