"""Command-line configuration: one dataclass per sub-command, filled from a YAML/TOML file and then the flags.

Each field's ``help`` metadata is its documentation and its ``--help`` text. The CLI only turns these into
constructor keyword arguments; the logic lives in the library.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, TypeVar, get_type_hints

T = TypeVar("T")


def _opt(default: Any, help: str, **kw: Any) -> Any:
    return field(default=default, metadata={"help": help, **kw})


@dataclass
class TrainArgs:
    """Train PS-GAIL (or GAIL) on recordings; with no --data, on the embedded synthetic traffic."""

    data: str | None = _opt(
        None,
        "file or folder of recordings (NGSIM trajectories-*.txt / portal CSV, CommonRoad XML); "
        "default: the embedded synthetic IDM+MOBIL highway traffic",
    )
    algo: str = _opt("psgail", "algorithm", choices=("psgail", "gail"))
    output: str = _opt("runs/psgail", "output folder: model.zip, config.json, TensorBoard logs")
    iterations: int = _opt(
        20, "policy iterations (one rollout of n_slots x n_steps pairs, one critic and one TRPO update each)"
    )
    n_slots: int = _opt(50, "env slots = controlled vehicles in total")
    n_steps: int = _opt(100, "steps per slot per iteration (batch = n_slots x n_steps)")
    horizon: int = _opt(100, "steps per episode (200 = 20 s in the paper)")
    agents_per_scene: int = _opt(10, "controlled vehicles per scene at the start (PS-GAIL; GAIL always uses 1)")
    curriculum_increment: int = _opt(10, "PS-GAIL curriculum: agents added per stage (0 disables the curriculum)")
    curriculum_every: int = _opt(10, "PS-GAIL curriculum: iterations per stage (200 in the paper)")
    curriculum_max: int = _opt(50, "PS-GAIL curriculum: most agents per scene")
    gamma: float = _opt(0.95, "discount factor (0.95 in phase 1 of the paper, 0.99 in the fine-tune)")
    target_kl: float = _opt(0.01, "TRPO trust-region size (0.01 in the original code, 0.1 in the paper text)")
    critic_epochs: int = _opt(40, "critic epochs per policy iteration")
    critic_batch_size: int = _opt(2000, "critic batch, half expert half policy")
    smoothing_time: float = _opt(0.5, "trajectory smoothing time constant in seconds (NGSIM loaders)")
    seed: int = _opt(0, "random seed")
    device: str = _opt("auto", "torch device (auto, cpu, cuda)")
    num_workers: int = _opt(1, "worker processes for the env (2 uses both cores); with --ray, Ray actors")
    ray: bool = _opt(False, "simulate in Ray actors (needs the 'ray' extra)")
    ray_address: str | None = _opt(
        None, "address of an existing Ray cluster ('auto' or host:port); default: start a local Ray"
    )
    tensorboard: bool | None = _opt(
        None,
        "write TensorBoard logs under OUTPUT/tb (needs the 'tensorboard' extra); default: when tensorboard is installed",
    )
    progress_bar: bool = _opt(True, "show a progress bar")
    verbose: int = _opt(1, "0 quiet, 1 training tables")


@dataclass
class EvaluateArgs:
    """Evaluate a trained model (or a baseline) against the log: RMSE at each horizon, emergent rates, realism."""

    model: str = _opt(
        "runs/psgail/model.zip",
        "model zip, or a baseline: logged_replay (replay), constant_velocity (cv), idm_mobil (idm), random",
    )
    data: str | None = _opt(None, "recordings to evaluate on (default: the embedded synthetic traffic)")
    output: str = _opt("runs/psgail/eval", "output folder for results (CSV + JSON)")
    n_controlled: str = _opt("all", "controlled vehicles per rollout: an integer or 'all'")
    n_rollouts: int = _opt(10, "rollouts (sampled start frame and vehicles)")
    horizon: int = _opt(100, "steps per rollout")
    realism_rollouts: int = _opt(0, "k rollouts per scene for the realism score (0: skip it)")
    seed: int = _opt(0, "random seed")
    smoothing_time: float = _opt(0.5, "trajectory smoothing of the loaders, seconds")


@dataclass
class PlotArgs:
    """Draw the paper's figures (RMSE vs horizon, emergent rates, RMSE vs controlled agents) from saved results."""

    results: list[str] = field(metadata={"help": "result folders or JSON files written by 'evaluate'", "nargs": "+"})
    output: str = _opt("runs/figures", "folder for the PNGs")


@dataclass
class RenderArgs:
    """Render a rollout of a model (or baseline) on a recording to GIF or MP4."""

    model: str = _opt(
        "runs/psgail/model.zip",
        "model zip, or a baseline: logged_replay (replay), constant_velocity (cv), idm_mobil (idm), random",
    )
    data: str | None = _opt(None, "recordings (default: the embedded synthetic traffic)")
    output: str = _opt("runs/psgail/rollout.gif", "output file (.gif or .mp4)")
    n_controlled: str = _opt("all", "controlled vehicles: an integer or 'all'")
    horizon: int = _opt(100, "steps to render")
    seed: int = _opt(0, "random seed")
    fps: int = _opt(10, "frames per second")


@dataclass
class DataArgs:
    """Inspect a recording, convert it to the cached scene format, or extract expert demonstrations."""

    path: str | None = _opt(None, "file or folder of recordings (default: the embedded synthetic traffic)")
    action: str = _opt(
        "inspect",
        "inspect: summary table; cache: load and cache; demos: extract and save demonstrations",
        choices=("inspect", "cache", "demos"),
    )
    output: str | None = _opt(None, "where 'demos' writes its .npz (default: demos.npz)")
    smoothing_time: float = _opt(0.5, "trajectory smoothing time constant, seconds")


def load_config_file(path: str) -> dict[str, Any]:
    """Options from a YAML (.yaml/.yml) or TOML (.toml) file; keys are the flag names with underscores.

    :param path: the file
    """
    p = Path(path)
    if not p.is_file():
        raise SystemExit(f"config file {path} does not exist")
    text = p.read_text()
    if p.suffix in (".yaml", ".yml"):
        import yaml

        data = yaml.safe_load(text) or {}
    elif p.suffix == ".toml":
        if sys.version_info >= (3, 11):
            import tomllib
        else:  # pragma: no cover
            import tomli as tomllib
        data = tomllib.loads(text)
    else:
        raise SystemExit(f"config file {path}: expected .yaml, .yml or .toml")
    if not isinstance(data, dict):
        raise SystemExit(f"config file {path}: expected a mapping of option names to values")
    return {k.replace("-", "_"): v for k, v in data.items()}


def add_arguments(parser: argparse.ArgumentParser, cls: type) -> None:
    """One flag per dataclass field, with its help text and default."""
    hints = get_type_hints(cls)
    parser.add_argument("--config", help="YAML or TOML file of options (flags given on the command line win)")
    for f in fields(cls):
        flag = "--" + f.name.replace("_", "-")
        kind = hints[f.name]
        meta = dict(f.metadata)
        help_text = meta.pop("help")
        required = f.default is dataclasses.MISSING
        if kind is bool or kind == (bool | None):
            # a None default means "decided at run time", which the help text itself explains
            shown = "" if f.default is None else f" (default {f.default})"
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=f"{help_text}{shown}")
            continue
        base = {int: int, float: float}.get(kind, str)  # type: ignore[call-overload]
        kw: dict[str, Any] = {"type": base, "default": None}
        kw.update(meta)
        if required:
            parser.add_argument(f.name, help=help_text, **{k: v for k, v in kw.items() if k != "default"})
        else:
            parser.add_argument(flag, help=f"{help_text} (default {f.default})", **kw)


def build_args(cls: type[T], namespace: argparse.Namespace) -> T:
    """Dataclass from defaults, then the config file, then the flags given."""
    values: dict[str, Any] = {}
    if getattr(namespace, "config", None):
        values.update(load_config_file(namespace.config))
    known = {f.name for f in fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(values) - known)
    if unknown:
        raise SystemExit(f"unknown option(s) in {namespace.config}: {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    for name in known:
        v = getattr(namespace, name, None)
        if v is not None:
            values[name] = v
    return cls(**values)


def dump_args(args: Any, path: Path) -> None:
    """Write the whole configuration next to the results, as JSON."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(dataclasses.asdict(args), indent=2, sort_keys=True))
