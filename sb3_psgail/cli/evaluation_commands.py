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
from sb3_psgail.visualization import render_rollout_video


#: short names accepted on the command line for the built-in baselines
ALIASES = {"replay": "logged_replay", "idm": "idm_mobil", "cv": "constant_velocity"}


def load_method(name: str) -> tuple[Any, str]:
    """A baseline by name, or a saved PSGAIL / GAIL / RecurrentTRPO model.

    :return: ``(model_or_driver, method name)``
    """
    name = ALIASES.get(name, name)
    if name in BASELINES:
        return BASELINES[name](), name
    path = Path(name)
    if not path.exists():
        raise SystemExit(f"{name}: no such model file, and not a baseline ({', '.join(sorted(BASELINES))})")
    import zipfile

    from sb3_psgail.adversarial import GAIL, PSGAIL
    from sb3_psgail.trpo_recurrent import RecurrentTRPO

    with zipfile.ZipFile(path) as z:
        data = z.read("data").decode()
    # the saved class is not recorded by SB3; try ours from the most specific
    # ("critic_kwargs": a model saved before the discriminator was renamed; its load converts the names)
    markers = {
        "PSGAIL": ('"curriculum"',),
        "GAIL": ('"discriminator_kwargs"', '"critic_kwargs"'),
        "RecurrentTRPO": ('"cg_max_steps"',),
    }
    for cls in (PSGAIL, GAIL, RecurrentTRPO):
        if any(marker in data for marker in markers[cls.__name__]):
            return cls.load(path, device="cpu"), path.parent.name or path.stem
    raise SystemExit(f"{name}: not a model saved by sb3-psgail")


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
    **kwargs: Any,
) -> tuple[list[EvaluationResult], list[pd.DataFrame]]:
    """Evaluate a method and (optionally) constant velocity and IDM + MOBIL on the same sampled instances.

    :param method: a model or a driver
    :param name: its name in the results
    :param scenes: the recordings to evaluate on
    :param baselines: also evaluate the baselines of :data:`~sb3_psgail.cli.report.COMPARISON_BASELINES`
    :param n_controlled: controlled vehicles per rollout, or ``"all"``
    :param kwargs: passed on to :func:`~sb3_psgail.evaluation.evaluate` (``n_rollouts``, ``horizon``, ``seed``)
    :return: the summaries (the method first) and their rollout rows
    """
    from sb3_psgail.sim.simulator import Simulator

    sim = Simulator(list(scenes))  # built once: every method sees the same instances (same seed, same simulator)
    methods: list[tuple[Any, str]] = [(method, name)]
    if baselines:
        methods += [(BASELINES[key](), key) for key in COMPARISON_BASELINES if key != name]
    results, frames = [], []
    for m, label in methods:
        df = evaluate(m, None, simulator=sim, n_controlled=n_controlled, method=label, **kwargs)
        results.append(summarize(df, label, realism=False))
        frames.append(df)
    return results, frames


def evaluate_command(args: EvaluateArgs, scenes: Sequence[Any]) -> Path:
    """Evaluate, write ``OUTPUT/results.json`` (+ CSV tables and ``config.json``) and print a table of the method and
    the baselines. Nothing is written before every result is computed, so a run stopped by SIGINT leaves nothing."""
    method, name = load_method(args.model)
    out = Path(args.output)
    kwargs: dict[str, Any] = {"n_rollouts": args.n_rollouts, "horizon": args.horizon, "seed": args.seed}
    n_controlled = _n_controlled(args.n_controlled)
    results, _ = compare_with_baselines(method, name, scenes, baselines=args.baselines, n_controlled=n_controlled, **kwargs)
    result = results[0]
    result.config["model"] = args.model
    if args.n_controlled == "all":
        result.rmse_vs_n_controlled = rmse_vs_n_controlled(method, scenes, (1, 5, 10, 20, "all"), **kwargs)
    if args.realism_rollouts > 0:
        real = evaluate(method, scenes, n_controlled="all", n_samples=args.realism_rollouts, method=name, **kwargs)
        result.realism = summarize(real, name).realism
    # written only once everything is computed: SIGINT before this leaves no folder, none with only a config.json
    with _sigint_deferred():
        save_results(results, out)
        dump_args(args, out / "config.json")
    data = "the embedded synthetic traffic" if args.data is None else args.data
    print_comparison(results, f"{name} on {data}: {args.n_rollouts} rollouts of {args.horizon} steps")
    print(f"wrote {out / 'results.json'}")
    return out


def plot_command(args: PlotArgs) -> dict[str, Path]:
    """Figures 1-3 from one or more result folders."""
    results = [r for folder in args.results for r in load_results(folder)]
    paths = plot_all(results, args.output)
    for p in paths.values():
        print(f"wrote {p}")
    return paths


def render_command(args: RenderArgs, scenes: Sequence[Any]) -> Path:
    """One rollout of a method, rendered to GIF/MP4."""
    method, name = load_method(args.model)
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
    print(f"wrote {path}")
    return path
