"""What ``train`` prints at its end: the verdict on the held-out scenes (one per source, each with its protocol, for
sources with options) and the commands to run next, which never point at the training scenes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sb3_psgail.cli.protocol import file_names


def print_verdict(model: Any, args: Any, validation: Any) -> None:
    """Evaluate the trained model and the baselines on the validation scenes with the verdict protocol; print it.

    With several sources, one verdict per source: car following over ``--horizon`` steps on a ``controlled=follower``
    source (its follower driven, its leader replaying), sampled rollouts of ``--eval-horizon`` steps on the others.
    """
    from sb3_psgail.cli.evaluation_commands import compare_with_baselines, count_vehicles
    from sb3_psgail.cli.protocol import protocol_words
    from sb3_psgail.cli.report import print_comparison
    from sb3_psgail.cli.train import default_label

    horizon = min(args.horizon, args.eval_horizon)
    label = default_label(args)
    if getattr(validation, "how", None) == "sources":
        print_sources_verdict(model, args, validation, label)
        return
    results, frames = compare_with_baselines(
        model, label, validation.scenes, n_controlled="all", n_rollouts=args.eval_rollouts, horizon=horizon, seed=args.seed
    )
    dt = float(validation.scenes[0].dt)
    print_comparison(
        results,
        protocol_words(
            label, validation.words(), args.eval_rollouts, horizon, dt, "all", count_vehicles(frames[0]), args.seed
        ),
    )


def print_next(args: Any, validation: Any) -> None:
    """The commands to run next; evaluate and render default to the validation scenes, never the training ones."""
    out = Path(args.output)
    print("next:")
    if getattr(validation, "how", None) == "sources":
        print_sources_next(args, validation)
    else:
        if validation is not None:
            print(
                f"  sb3-psgail evaluate --model {out / 'model.zip'} --output {out / 'eval'}"
                "   # validation scenes, same protocol"
            )
        else:
            print(
                f"  sb3-psgail evaluate --model {out / 'model.zip'} --data RECORDINGS-NOT-TRAINED-ON --output {out / 'eval'}"
            )
        print(f"  sb3-psgail plot {out / 'eval'} --output {out / 'figures'}")
        print(f"  sb3-psgail render --model {out / 'model.zip'} --output {out / 'rollout.gif'}")
    if args.tensorboard:
        print(f"  tensorboard --logdir {out / 'tb'}")


def print_sources_verdict(model: Any, args: Any, validation: Any, label: str) -> None:
    """One verdict per source: car following over ``--horizon`` steps on a ``controlled=follower`` source (its follower
    driven, its leader replaying), the sampled verdict of ``--eval-horizon`` steps on the others.

    :param model: the trained model
    :param args: the run's :class:`~sb3_psgail.cli.config.TrainArgs`
    :param validation: the held-out scenes per source
    :param label: the model's name in the tables
    """
    from sb3_psgail.cli.evaluation_commands import compare_with_baselines
    from sb3_psgail.cli.report import print_comparison
    from sb3_psgail.cli.training_data import car_following_followers

    for part in validation.parts:
        if part.protocol == "sampled":
            print_verdict(model, args, part.validation)
            continue
        scenes = part.validation.scenes
        results, _ = compare_with_baselines(
            model, label, scenes, protocol="car_following", followers=car_following_followers(scenes), horizon=args.horizon
        )
        dt = float(scenes[0].dt)
        print_comparison(
            results,
            f"{label} against constant velocity and IDM + MOBIL on {part.validation.words()}: car following, "
            f"{len(scenes)} pairs, each follower controlled for {args.horizon * dt:g} s ({args.horizon} steps) from "
            "0.5 s after its first frame, its leader replaying, deterministic",
        )


def print_sources_next(args: Any, validation: Any) -> None:
    """``evaluate`` (each source's validation files with its protocol, into ``eval/source<k>``), ``plot`` and
    ``render`` (on the first source's first validation file)."""
    out = Path(args.output)
    print(
        f"  sb3-psgail evaluate --model {out / 'model.zip'} --output {out / 'eval'}"
        "   # each source's validation scenes, same protocol"
    )
    folders = " ".join(str(out / "eval" / f"source{k}") for k in range(len(validation.parts)))
    print(f"  sb3-psgail plot {folders} --output {out / 'figures'}")
    first = ",".join(file_names(validation.parts[0].validation.scenes[:1]))
    print(f"  sb3-psgail render --model {out / 'model.zip'} --data {first} --output {out / 'rollout.gif'}")


__all__ = ["print_next", "print_sources_next", "print_sources_verdict", "print_verdict"]
