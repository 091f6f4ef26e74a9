"""The ``evaluate``, ``plot`` and ``render`` sub-commands: thin glue from CLI arguments to ``sb3_psgail.evaluation``."""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from sb3_psgail.cli.config import EvaluateArgs, PlotArgs, RenderArgs, dump_args
from sb3_psgail.cli.report import COMPARISON_BASELINES, print_comparison
from sb3_psgail.common.observation_config import model_observation_config
from sb3_psgail.evaluation import (
    BASELINES,
    EvaluationResult,
    evaluate,
    load_results,
    plot_all,
    rmse_vs_n_controlled,
    save_results,
    summarize,
)
from sb3_psgail.evaluation.long_horizon import evaluate_car_following
from sb3_psgail.evaluation.plots import plot_rates_over_time
from sb3_psgail.extras import is_available
from sb3_psgail.visualization import render_rollout_video


#: short names accepted on the command line for the built-in baselines
ALIASES = {"replay": "logged_replay", "idm": "idm_mobil", "cv": "constant_velocity"}


def load_method(name: str) -> tuple[Any, str]:
    """A baseline by name, a pretrained driver by name, or a saved PSGAIL / GAIL / RAIL / RecurrentTRPO model.

    :return: ``(model_or_driver, method name)``: a model's name is the label its ``config.json`` records, else its
        folder's name
    :raises ValueError: a folder, a damaged zip or a zip that is not a model (named, with what was expected)
    """
    name = ALIASES.get(name, name)
    if name in BASELINES:
        return BASELINES[name](), name
    from sb3_psgail.adversarial.checkpoint import load_model
    from sb3_psgail.pretrained import PRETRAINED, load_pretrained_path

    if name in PRETRAINED:
        return load_model(load_pretrained_path(name), device="cpu"), name
    path = Path(name)
    if not path.exists():
        raise SystemExit(
            f"{name}: no such model file, and not a baseline ({', '.join(sorted(BASELINES))}) or a pretrained driver "
            f"({', '.join(sorted(PRETRAINED))})"
        )
    from sb3_psgail.cli.protocol import read_run_config

    run = read_run_config(name) or {}
    return load_model(path, device="cpu"), str(run.get("model_label") or path.parent.name or path.stem)


def count_vehicles(df: pd.DataFrame) -> int:
    """Vehicles controlled over all rollouts of an evaluation (each rollout's vehicles counted once)."""
    if df.empty:
        return 0
    return len(df[["rollout", "sample", "vehicle_index"]].drop_duplicates())


def _eval_scenes(args: Any, run: dict[str, Any] | None, load: Any) -> tuple[list[Any], str]:
    """The scenes an ``evaluate`` / ``render`` runs on and their description in words.

    Without ``--data``: a model's recorded validation scenes (the protocol of train's verdict), else the synthetic
    traffic. With it: ``--data``, or its ``--val-split`` share, refused where it overlaps the model's training scenes.
    """
    from sb3_psgail.cli.data_commands import describe_data
    from sb3_psgail.cli.protocol import Validation, check_no_overlap, held_out_indices, validation_from_record

    if args.data is None and run and run.get("validation", {}).get("how") == "sources":
        from sb3_psgail.cli.config import ConfigError

        parts = run["validation"]["parts"]
        raise ConfigError(
            f"this model trained on {len(parts)} sources ({', '.join(p['source'] for p in parts)}): render one at a "
            "time with --data set to its validation files (config.json lists them under validation.parts[].files)"
        )
    if args.data is None and run and run.get("validation", {}).get("how") in ("split", "val_data", "synthetic"):
        validation = validation_from_record(run["validation"], load)
        return validation.scenes, validation.words()
    scenes = load(args.data)
    where = describe_data(args.data)
    split = getattr(args, "val_split", 0.0)
    if split > 0:
        n = len(scenes)
        held = set(held_out_indices(n, split))
        scenes = [s for i, s in enumerate(scenes) if i in held]
        where = Validation(scenes, args.data or "synthetic", "split", split, n_of=n).words()
    if not getattr(args, "allow_overlap", False):
        check_no_overlap(scenes, run, f"--data {args.data}" if args.data else "the synthetic traffic")
    return scenes, where


@contextlib.contextmanager
def _sigint_deferred() -> Iterator[None]:
    """SIGINT while the results are written takes effect after the last file, so the folder is complete or absent."""
    if threading.current_thread() is not threading.main_thread():  # signal handlers can only be set there
        yield
        return
    got: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: got.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if got:
        print("SIGINT while the results were written: wrote them all first", file=sys.stderr)


def _n_controlled(value: str) -> Any:
    if value == "all":
        return value
    try:
        n = int(value)
    except ValueError:
        raise SystemExit(f"--n-controlled must be an integer or 'all', got {value!r}") from None
    return n


def compare_with_baselines(
    method: Any,
    name: str,
    scenes: Sequence[Any],
    *,
    baselines: bool = True,
    n_controlled: Any = "all",
    protocol: str = "sampled",
    followers: Sequence[int] | None = None,
    **kwargs: Any,
) -> tuple[list[EvaluationResult], list[pd.DataFrame]]:
    """Evaluate a method and (optionally) constant velocity and IDM + MOBIL on the same sampled instances.

    The summaries hold the rates and diagnostics per second of the rollout (``over_time``).

    :param method: a model or a driver
    :param name: its name in the results
    :param scenes: the recordings to evaluate on
    :param baselines: also evaluate the baselines of :data:`~sb3_psgail.cli.report.COMPARISON_BASELINES`
    :param n_controlled: controlled vehicles per rollout, or ``"all"``
    :param protocol: ``"sampled"`` (:func:`~sb3_psgail.evaluation.evaluate`) or ``"car_following"``
        (:func:`~sb3_psgail.evaluation.long_horizon.evaluate_car_following`, with ``horizon`` in steps)
    :param followers: car following: the follower's vehicle id per scene (None: found by position)
    :param kwargs: passed on to :func:`~sb3_psgail.evaluation.evaluate` (``n_rollouts``, ``horizon``, ``seed``)
    :return: the summaries (the method first) and their rollout rows
    """
    from sb3_psgail.sim.simulator import Simulator

    # built once: every method sees the same instances (same seed, same simulator), with the model's observation settings
    sim = Simulator(list(scenes), observation_config=model_observation_config(method))
    methods: list[tuple[Any, str]] = [(method, name)]
    if baselines:
        methods += [(BASELINES[key](), key) for key in COMPARISON_BASELINES if key != name]
    results, frames = [], []
    for m, label in methods:
        if protocol == "car_following":
            horizon_s = int(kwargs.get("horizon", 200)) * sim.dt
            df = evaluate_car_following(m, simulator=sim, horizon_s=horizon_s, followers=followers, method=label)
        else:
            df = evaluate(m, None, simulator=sim, n_controlled=n_controlled, method=label, **kwargs)
        results.append(summarize(df, label, realism=False))
        frames.append(df)
    return results, frames


def evaluate_command(args: EvaluateArgs, load: Any, where: str | None = None) -> Path:
    """Evaluate, write ``OUTPUT/results.json`` (+ CSV tables and ``config.json``) and print a table of the method and
    the baselines. Nothing is written before every result is computed, so a run stopped by SIGINT leaves nothing.

    :param args: the options
    :param load: ``load(data) -> scenes`` with the command's loader options
    :param where: the scenes in words, for the table's first line (default: from ``--data`` or the model's record)
    """
    from sb3_psgail.cli.protocol import protocol_words, read_run_config

    run = read_run_config(args.model)
    if args.data is None and run and run.get("validation", {}).get("how") == "sources":
        return evaluate_sources(args, run, load)
    method, name = load_method(args.model)
    name = args.label or name
    scenes, described = _eval_scenes(args, run, load)
    where = where or described
    kind, followers = resolve_protocol(args.protocol, scenes)
    protocol = (run or {}).get("verdict") or {}
    n_rollouts = args.n_rollouts or int(protocol.get("n_rollouts") or DEFAULT_ROLLOUTS)
    default_horizon = CAR_FOLLOWING_HORIZON if kind == "car_following" else int(protocol.get("horizon") or DEFAULT_HORIZON)
    horizon = args.horizon or default_horizon
    seed = args.seed if args.seed is not None else int(protocol.get("seed", 0))
    out = Path(args.output)
    kwargs: dict[str, Any] = {"n_rollouts": n_rollouts, "horizon": horizon, "seed": seed}
    if args.min_horizon > 0:
        kwargs["min_horizon"] = args.min_horizon
    n_controlled = _n_controlled(args.n_controlled)
    results, frames = compare_with_baselines(
        method,
        name,
        scenes,
        baselines=args.baselines,
        n_controlled=n_controlled,
        protocol=kind,
        followers=followers,
        **kwargs,
    )
    result = results[0]
    result.config["model"] = args.model
    result.config["label"] = name
    result.config["protocol"] = kind
    if args.n_controlled == "all" and kind == "sampled":
        from sb3_psgail.sim.simulator import Simulator

        most = Simulator(list(scenes)).max_window_count(horizon, PRIME_STEPS)  # the counts the recordings can serve
        counts = [n for n in SWEEP_COUNTS if n <= most]
        # the baselines too, so that Fig. 3 draws them next to the model
        drivers = [method] + [BASELINES[r.method]() for r in results[1:]]
        for r, driver in zip(results, drivers, strict=True):
            r.rmse_vs_n_controlled = rmse_vs_n_controlled(driver, scenes, (*counts, "all"), **kwargs)
    if args.realism_rollouts > 0:
        real = evaluate(method, scenes, n_controlled="all", n_samples=args.realism_rollouts, method=name, **kwargs)
        result.realism = summarize(real, name).realism
    # written only once everything is computed: SIGINT before this leaves no folder, none with only a config.json
    with _sigint_deferred():
        save_results(results, out)  # over_time.csv among them: the rates and diagnostics per second of the rollout
        extra = {"n_rollouts_used": n_rollouts, "horizon_used": horizon, "seed_used": seed}
        dump_args(args, out / "config.json", extra=extra)
        if is_available("matplotlib"):
            print(f"wrote {plot_rates_over_time(results, out / 'fig2_over_time.png')}")
    dt = float(scenes[0].dt)
    if kind == "car_following":
        words = (
            f"{name} against constant velocity and IDM + MOBIL on {where}: car following, {len(scenes)} pairs, each "
            f"follower controlled for {horizon * dt:g} s ({horizon} steps) from 0.5 s after its first frame, its leader "
            "replaying, deterministic"
            + (" (--protocol auto: every recording is a named pair)" if args.protocol == "auto" else "")
        )
    else:
        words = protocol_words(name, where, n_rollouts, horizon, dt, n_controlled, count_vehicles(frames[0]), seed)
    print_comparison(results, words)
    print(f"wrote {out / 'results.json'}")
    return out


def evaluate_sources(args: EvaluateArgs, run: dict[str, Any], load: Any) -> Path:
    """``evaluate`` without ``--data`` of a model trained on several sources: each source's validation files with the
    protocol of train's verdict for it (car following over the run's ``--horizon`` for a ``controlled=follower``
    source, the sampled verdict on the others), into ``OUTPUT/source<k>``.

    :param args: the options (``--horizon``, ``--n-rollouts``, ``--seed`` given here apply to every source)
    :param run: the model's ``config.json``
    :param load: ``load(data) -> scenes`` with the command's loader options
    :return: the output folder
    """
    import dataclasses

    out = Path(args.output)
    parts = run["validation"]["parts"]
    for k, part in enumerate(parts):
        following = part["protocol"] == "car_following"
        sub = dataclasses.replace(
            args,
            data=",".join(part["files"]),
            output=str(out / f"source{k}"),
            protocol="car_following" if following else "sampled",
            horizon=args.horizon or (int(run.get("horizon") or CAR_FOLLOWING_HORIZON) if following else None),
        )
        print(f"source {k + 1} of {len(parts)}: {part['source']}")
        evaluate_command(sub, load, where=_part_words(part))
    folders = " ".join(str(out / f"source{k}") for k in range(len(parts)))
    print(f"next: sb3-psgail plot {folders} --output {out / 'figures'}")
    return out


def _part_words(part: dict[str, Any]) -> str | None:
    """A source's validation scenes in the words of train's verdict (None for a record without its scene count)."""
    from sb3_psgail.cli.protocol import Validation

    if not part.get("n_of"):
        return None
    return Validation(list(part["scenes"]), part["data"], part["how"], part["val_split"], n_of=part["n_of"]).words()


#: steps of a car-following evaluation when --horizon is not given (20 s at 10 Hz)
CAR_FOLLOWING_HORIZON = 200


def resolve_protocol(protocol: str, scenes: Sequence[Any]) -> tuple[str, list[int] | None]:
    """The protocol of ``evaluate --protocol`` and, for car following, each pair's follower id.

    :param protocol: ``auto``, ``sampled`` or ``car_following``
    :param scenes: the recordings
    :return: ``(sampled | car_following, followers)``: ``auto`` is car following when every recording is named as a
        pair (``trajectories-i80-pair-<follower>-<leader>``: the ``controlled=follower`` rule of training), else sampled;
        the followers are the named ones (None: found by position, for pairs named otherwise)
    """
    from sb3_psgail.data.sources import pair_follower_id

    try:
        named = [pair_follower_id(s) for s in scenes]
    except ValueError:
        named = None
    if protocol == "auto":
        return ("car_following", named) if named else ("sampled", None)
    return protocol, named if protocol == "car_following" else None


#: controlled counts of the Fig. 3 sweep (those above what the recordings hold over one window are left out)
SWEEP_COUNTS = (1, 5, 10, 20)
#: logged frames before each rollout (``evaluate``'s default)
PRIME_STEPS = 5
#: rollouts and steps of ``evaluate`` for a method without a recorded verdict protocol (a baseline, a foreign zip)
DEFAULT_ROLLOUTS = 10
DEFAULT_HORIZON = 50


def plot_command(args: PlotArgs) -> dict[str, Path]:
    """Figures 1-3 from one or more result folders, each method under its label.

    Folders written by ``evaluate`` each hold their model and the baselines: a baseline is drawn once (from the first
    folder that has it), and a model label that two folders share is told apart by its folder's name.
    """
    results: list[EvaluationResult] = []
    for folder in args.results:
        for r in load_results(folder):
            names = [x.method for x in results]
            if r.method in names:
                if r.method in BASELINES:
                    continue
                r.method = f"{r.method} ({Path(folder).name})"
            results.append(r)
    paths = plot_all(results, args.output)
    for p in paths.values():
        print(f"wrote {p}")
    return paths


def render_command(args: RenderArgs, load: Any) -> Path:
    """One rollout of a method, rendered to GIF/MP4; without ``--data``, on the model's validation scenes."""
    from sb3_psgail.cli.protocol import read_run_config

    method, name = load_method(args.model)
    name = args.label or name
    run = read_run_config(args.model)
    scenes, where = _eval_scenes(args, run, load)
    df = evaluate(
        method,
        scenes,
        n_controlled=_n_controlled(args.n_controlled),
        n_rollouts=1,
        horizon=args.horizon,
        seed=args.seed,
        method=name,
    )
    path = render_rollout_video(df, scenes, args.output, fps=args.fps)
    print(f"wrote {path} ({name} on {where})")
    return path


def scene_title(df: pd.DataFrame, scenes: Sequence[Any]) -> str:
    """The scene of a one-rollout evaluation, named for a picture's title."""
    index = int(df["scene_index"].iloc[0]) if len(df) else 0
    return str(scenes[index].scene_id)
