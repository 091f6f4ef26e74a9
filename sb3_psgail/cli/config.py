"""Command-line configuration: one dataclass per sub-command, filled from a YAML/TOML file and then the flags.

Each field's ``help`` metadata is its documentation and its ``--help`` text. The CLI only turns these into
constructor keyword arguments; the logic lives in the library.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, TypeVar, get_type_hints

from sb3_psgail.common.files import atomic_write_text
from sb3_psgail.datatypes.errors import describe_not_utf8

T = TypeVar("T")


#: metadata keys of :func:`_opt` that are checks, not argparse keywords
_CHECKS = ("min", "max", "min_open", "even", "sources")

#: the names of :data:`sb3_psgail.adversarial.presets.PRESETS` (not imported: it needs torch, and --help should not)
PRESET_NAMES = ("original", "legacy")
#: ``WGANGPDiscriminator``'s window encoders (``WINDOW_ENCODERS``), here without importing torch
WINDOW_ENCODER_NAMES = ("gru", "flat")

#: train options that may differ from the checkpoint's configuration on ``--resume``
RESUME_OVERRIDES = (
    "iterations",
    "verbose",
    "progress_bar",
    "log_every",
    "checkpoint_every",
    "keep_checkpoints",
    "threads",
)


class ConfigError(ValueError):
    """A bad option value, from the command line or a config file; the CLI prints it as one line and exits 2."""


def _opt(default: Any, help: str, **kw: Any) -> Any:
    """A dataclass field with its help text, argparse keywords (``choices``) and checks (``min``, ``max``,
    ``min_open``: the minimum itself is excluded, ``even``)."""
    return field(default=default, metadata={"help": help, **kw})


THREADS_HELP = (
    "torch threads of this process (and numpy/BLAS threads of its worker processes); 1 keeps a busy 2-core machine "
    "from thrashing"
)
SHORT_TRACKS_HELP = "NGSIM: a track shorter than the minimum stops the load (unset, error) or is dropped and counted (drop)"
IGNORE_UNKNOWN_HELP = "in a folder, skip files that are not recordings instead of stopping"
UNITS_HELP = (
    "NGSIM: the file's unit, ft (as published) or m; auto takes the one in which every vehicle's length and width "
    "fit its v_Class (motorcycle, auto, truck)"
)
UNITS_CHOICES = ("auto", "ft", "m")


@dataclass
class TrainArgs:
    """Train PS-GAIL, GAIL or RAIL on recordings; with no --data, on the embedded synthetic traffic (dense, with an
    on-ramp). --recipe NAME starts from a named configuration ('sb3-psgail recipes' lists them)."""

    data: str | None = _opt(
        None,
        "file or folder of recordings (NGSIM trajectories-*.txt / portal CSV, CommonRoad XML), several separated by "
        "commas, or 'synthetic[:SEED]'; each may take options PATH[:SHARE][:controlled=all|follower][:holdout=spread|last]"
        ": its share of the controlled vehicles (every source or none), which vehicles are controlled and are experts "
        "(follower: only the follower of each trajectories-i80-pair-<follower>-<leader> recording; judged by car "
        "following), how its --val-split share is held out (last: the latest by start time); when not given: the "
        "embedded synthetic traffic (dense, with an on-ramp)",
        sources=True,
    )
    recipe: str | None = _opt(
        None, "start from this recipe's options ('sb3-psgail recipes' lists them); flags and --config win over it"
    )
    algo: str = _opt("psgail", "algorithm", choices=("psgail", "gail", "rail"))
    label: str | None = _opt(None, "name of the model in results and figures; when not given: ALGO/OUTPUT-FOLDER-NAME")
    preset: str | None = _opt(
        None,
        "named settings of the trainer (original: the paper's code; legacy: this library's defaults before the realism "
        "ablation); the options given here still apply over it",
        choices=PRESET_NAMES,
    )
    output: str = _opt("runs/psgail", "output folder: model.zip, config.json, TensorBoard logs")
    iterations: int = _opt(
        70, "policy iterations (one rollout of n_slots x n_steps pairs, one discriminator and one TRPO update each)", min=1
    )
    n_slots: int = _opt(80, "env slots = controlled vehicles in total", min=1)
    n_steps: int = _opt(50, "steps per slot per iteration (batch = n_slots x n_steps)", min=1)
    horizon: int = _opt(50, "steps per episode (200 = 20 s in the paper)", min=1)
    min_horizon: int = _opt(
        0,
        "episodes follow the data: as long as the recording allows up to --horizon, at least this many steps, so that "
        "recordings shorter than --horizon still train (0: every episode lasts --horizon)",
        min=0,
    )
    agents_per_scene: int = _opt(10, "controlled vehicles per scene at the start (PS-GAIL; GAIL always uses 1)", min=1)
    curriculum_increment: int = _opt(10, "PS-GAIL curriculum: agents added per stage (0 disables the curriculum)", min=0)
    curriculum_every: int = _opt(15, "PS-GAIL curriculum: iterations per stage (200 in the paper)", min=1)
    curriculum_max: int = _opt(
        40, "PS-GAIL curriculum: most agents per scene (capped at what the recordings hold over one window)", min=1
    )
    gamma: float = _opt(0.95, "discount factor (0.95 in phase 1 of the paper, 0.99 in the fine-tune)", min=0.0, max=1.0)
    gae_lambda: float = _opt(
        1.0, "GAE factor (1: Monte-Carlo returns minus the value, as in the paper's code)", min=0.0, max=1.0
    )
    target_kl: float = _opt(
        0.01, "TRPO trust-region size (0.01 in the original code, 0.1 in the paper text)", min=0.0, min_open=True
    )
    disc_epochs: int = _opt(
        5, "discriminator epochs per policy iteration (the demo's 5; the library's 10; the paper's 40)", min=1
    )
    disc_batch_size: int = _opt(1000, "discriminator batch, half expert half policy (2000 in the paper)", min=2, even=True)
    disc_sequence_length: int = _opt(
        1, "pairs the discriminator scores at once: 1 single pairs (the paper's), L > 1 a vehicle's last L", min=1
    )
    disc_window_encoder: str = _opt(
        "gru",
        "with --disc-sequence-length > 1: a GRU over the window, or the pairs side by side (flat, faster)",
        choices=WINDOW_ENCODER_NAMES,
    )
    finetune_iterations: int = _opt(
        0, "policy iterations of a second phase after --iterations, as in the paper's fine-tune (0: none)", min=0
    )
    finetune_gamma: float = _opt(0.99, "discount factor of the fine-tune", min=0.0, max=1.0)
    finetune_n_steps: int = _opt(0, "steps per slot per fine-tune iteration (0: --n-steps)", min=0)
    finetune_agents: int = _opt(
        0, "controlled vehicles per scene in the fine-tune, no curriculum (PS-GAIL, RAIL; 0: --curriculum-max)", min=0
    )
    init_from: str | None = _opt(
        None,
        "start from the policy and discriminator weights of this saved model (a model zip or a pretrained driver's "
        "name) instead of random ones; its optimizers and iteration count are not taken",
    )
    penalty_weight: float = _opt(1.0, "RAIL: weight of the collision, offroad and hard-brake penalties", min=0.0)
    smoothing_time: float = _opt(0.5, "trajectory smoothing time constant in seconds (NGSIM loaders)", min=0.0)
    short_tracks: str | None = _opt(None, SHORT_TRACKS_HELP, choices=("error", "drop"))
    units: str = _opt("auto", UNITS_HELP, choices=UNITS_CHOICES)
    ignore_unknown: bool = _opt(False, IGNORE_UNKNOWN_HELP)
    val_data: str | None = _opt(
        None,
        "recordings of the verdict (validation), never trained on; when not given: the --val-split of --data "
        "(a fresh synthetic recording for the synthetic traffic)",
    )
    val_split: float = _opt(
        0.25,
        "share of the --data scenes held out for the verdict, evenly in load order (0.25: every 4th); 0 trains on all "
        "and gives no verdict unless --val-data is given",
        min=0.0,
        max=0.5,
    )
    eval_rollouts: int = _opt(
        10,
        "rollouts of the verdict printed at the end: the saved model against constant velocity and IDM on the "
        "validation scenes (0: skip it; the training scenes stay the same)",
        min=0,
    )
    eval_horizon: int = _opt(50, "steps per rollout of the verdict (at most --horizon)", min=1)
    keep_best: int = _opt(
        0,
        "every N iterations (and at the end), judge the driver against constant velocity on selection scenes held out "
        "of training and of the verdict, and save the best as model.zip (the last iteration stays in "
        "OUTPUT/checkpoints); 0: model.zip is the last iteration",
        min=0,
    )
    select_split: float = _opt(
        0.15,
        "with --keep-best: share of each source's training scenes held out for the selection (by the source's holdout "
        "rule); the synthetic traffic uses a fresh recording of a third seed instead",
        **{"min": 0.0, "min_open": True, "max": 0.5},
    )
    select_rollouts: int = _opt(20, "with --keep-best: sampled rollouts per selection (car following: every pair)", min=1)
    seed: int = _opt(0, "random seed")
    device: str = _opt("auto", "torch device (auto, cpu, cuda)")
    threads: int = _opt(1, THREADS_HELP, min=1)
    num_workers: int = _opt(1, "worker processes for the env (2 uses both cores); with --ray, Ray actors", min=1)
    ray: bool = _opt(False, "simulate in Ray actors (needs the 'ray' extra)")
    ray_address: str | None = _opt(
        None, "address of an existing Ray cluster ('auto' or host:port); when not given: start a local Ray"
    )
    tensorboard: bool | None = _opt(
        None,
        "write TensorBoard logs under OUTPUT/tb (needs the 'tensorboard' extra); when not given: when tensorboard is "
        "installed",
    )
    progress_bar: bool = _opt(True, "show a progress bar")
    log_every: int = _opt(
        10,
        "print one line (pairs, validation RMSE against constant velocity, accel realism) every N iterations; 0: none",
        min=0,
    )
    verbose: int = _opt(0, "0: progress bar and the compact lines; 1: also SB3's training tables", min=0)
    checkpoint_every: int = _opt(
        10,
        "write a checkpoint to OUTPUT/checkpoints every N iterations (0: only at the end and on SIGINT/SIGTERM, "
        "which always save one)",
        min=0,
    )
    keep_checkpoints: int = _opt(2, "checkpoints kept in OUTPUT/checkpoints (older ones are deleted)", min=1)
    resume: str | None = _opt(
        None,
        "continue the run of this output folder (or checkpoint folder) from its last checkpoint, exactly, with the "
        f"configuration it was started with; only {', '.join('--' + n.replace('_', '-') for n in RESUME_OVERRIDES)} "
        "and --output may be given with it",
    )


MODEL_HELP = (
    "model zip, a pretrained driver's name (sb3_psgail.pretrained lists them: us101-psgail, us101-gail, us101-i80-rail, "
    "us101-i80-psgail), or a baseline: "
    "logged_replay (replay), constant_velocity (cv), idm_mobil (idm), random"
)


@dataclass
class EvaluateArgs:
    """Evaluate a trained model (or a baseline) against the log: RMSE at each horizon, emergent rates, realism.

    With no --data, a model trained by 'sb3-psgail train' is evaluated on the validation scenes its config.json
    records, with the protocol of train's verdict (rollouts, horizon, seed), unless given here."""

    model: str = _opt("runs/psgail/model.zip", MODEL_HELP)
    data: str | None = _opt(
        None,
        "recordings to evaluate on (as train's --data); when not given: the model's validation scenes from its "
        "config.json, else the embedded synthetic traffic",
    )
    val_split: float = _opt(
        0.0,
        "evaluate only on this share of the --data scenes, the ones train --val-split holds out (0: all of them)",
        min=0.0,
        max=0.5,
    )
    allow_overlap: bool = _opt(False, "evaluate even on scenes the model was trained on (its config.json lists them)")
    label: str | None = _opt(None, "name of the method in the results and figures; when not given: the model's label")
    output: str = _opt("runs/psgail/eval", "output folder for results (CSV + JSON)")
    n_controlled: str = _opt("all", "controlled vehicles per rollout: an integer or 'all'")
    n_rollouts: int | None = _opt(
        None, "rollouts (sampled start frame and vehicles); when not given: the model's verdict protocol, else 10", min=1
    )
    horizon: int | None = _opt(None, "steps per rollout; when not given: the model's verdict protocol, else 50 (5 s)", min=1)
    min_horizon: int = _opt(
        0,
        "sample instances of at least this many steps, each as long as its recording allows up to --horizon, so that "
        "recordings shorter than the horizon count at the horizons they reach (0: every rollout lasts --horizon)",
        min=0,
    )
    protocol: str = _opt(
        "auto",
        "sampled: --n-rollouts instances of --n-controlled vehicles; car_following: one instance per recording of a "
        "leader-follower pair (e.g. the I-80 pairs), its follower controlled from 0.5 s after its first frame for "
        "--horizon steps (default 200, 20 s), its leader replaying (--n-controlled and --n-rollouts are then unused); "
        "auto: car_following when every recording is named trajectories-i80-pair-<follower>-<leader>, else sampled",
        choices=("auto", "sampled", "car_following"),
    )
    realism_rollouts: int = _opt(0, "k rollouts per scene for the realism score (0: skip it)", min=0)
    baselines: bool = _opt(True, "also evaluate constant velocity and IDM on the same instances, as rows of the table")
    seed: int | None = _opt(None, "random seed; when not given: the model's verdict protocol, else 0")
    smoothing_time: float = _opt(0.5, "trajectory smoothing of the loaders, seconds", min=0.0)
    short_tracks: str | None = _opt(None, SHORT_TRACKS_HELP, choices=("error", "drop"))
    units: str = _opt("auto", UNITS_HELP, choices=UNITS_CHOICES)
    ignore_unknown: bool = _opt(False, IGNORE_UNKNOWN_HELP)
    threads: int = _opt(1, THREADS_HELP, min=1)


@dataclass
class PlotArgs:
    """Draw the paper's figures (RMSE vs horizon, emergent rates, RMSE vs controlled agents) from saved results."""

    results: list[str] = field(
        metadata={"help": "result folders or JSON files written by 'evaluate' (each drawn under its label)", "nargs": "+"}
    )
    output: str = _opt("runs/figures", "folder for the PNGs")


@dataclass
class RenderArgs:
    """Render a rollout of a model (or baseline) on a recording to GIF or MP4."""

    model: str = _opt("runs/psgail/model.zip", MODEL_HELP)
    data: str | None = _opt(
        None,
        "recordings (as train's --data); when not given: the model's validation scenes from its config.json, else the "
        "embedded synthetic traffic",
    )
    label: str | None = _opt(None, "name of the method in the picture; when not given: the model's label")
    output: str = _opt("runs/psgail/rollout.gif", "output file (.gif or .mp4)")
    n_controlled: str = _opt("all", "controlled vehicles: an integer or 'all'")
    horizon: int = _opt(100, "steps to render", min=1)
    seed: int = _opt(0, "random seed")
    fps: int = _opt(10, "frames per second", min=1)
    smoothing_time: float = _opt(0.5, "trajectory smoothing of the loaders, seconds", min=0.0)
    short_tracks: str | None = _opt(None, SHORT_TRACKS_HELP, choices=("error", "drop"))
    units: str = _opt("auto", UNITS_HELP, choices=UNITS_CHOICES)
    ignore_unknown: bool = _opt(False, IGNORE_UNKNOWN_HELP)
    threads: int = _opt(1, THREADS_HELP, min=1)


@dataclass
class SimulateArgs:
    """Drive an ego among traffic (a trained model, IDM, constant velocity or the log), render it and print the rates."""

    traffic: str = _opt(
        "idm",
        "what drives the other vehicles: a model zip, a pretrained driver's name, or replay, idm, constant_velocity (cv)",
    )
    ego: str = _opt(
        "idm", "the ego: idm, constant_velocity (cv), replay (its own log), a pretrained driver's name, or a model zip"
    )
    data: str | None = _opt(None, "recordings (default: the embedded synthetic traffic)")
    output: str | None = _opt("simulate.gif", "video of the first episode (.gif or .mp4); 'none' renders nothing")
    episodes: int = _opt(1, "episodes to run (the rates are over all of them; the first is rendered)", min=1)
    horizon: int = _opt(100, "steps per episode", min=1)
    prime_steps: int = _opt(5, "logged frames the ego must have before the start", min=2)
    ego_id: str | None = _opt(None, "vehicle id of the ego (default: a random vehicle present over the whole episode)")
    seed: int = _opt(0, "random seed of the sampled episodes")
    fps: int = _opt(10, "frames per second of the video", min=1)
    smoothing_time: float = _opt(0.5, "trajectory smoothing of the loaders, seconds", min=0.0)
    short_tracks: str | None = _opt(None, SHORT_TRACKS_HELP, choices=("error", "drop"))
    units: str = _opt("auto", UNITS_HELP, choices=UNITS_CHOICES)
    ignore_unknown: bool = _opt(False, IGNORE_UNKNOWN_HELP)
    threads: int = _opt(1, THREADS_HELP, min=1)


@dataclass
class DataArgs:
    """Inspect a recording, convert it to the cached scene format, or extract expert demonstrations."""

    data: str | None = _opt(
        None,
        "file or folder of recordings; when not given: the embedded synthetic traffic; --path is a deprecated alias",
        aliases=("--path",),
    )
    action: str = _opt(
        "inspect",
        "inspect: summary table; cache: load and cache; demos: extract and save demonstrations",
        choices=("inspect", "cache", "demos"),
    )
    output: str | None = _opt(None, "where 'demos' writes its .npz; when not given: demos.npz")
    smoothing_time: float = _opt(0.5, "trajectory smoothing time constant, seconds", min=0.0)
    short_tracks: str | None = _opt(None, SHORT_TRACKS_HELP, choices=("error", "drop"))
    units: str = _opt("auto", UNITS_HELP, choices=UNITS_CHOICES)
    ignore_unknown: bool = _opt(False, IGNORE_UNKNOWN_HELP)
    threads: int = _opt(1, THREADS_HELP, min=1)


@dataclass
class RecipesArgs:
    """List the recipes (named training configurations) that 'train --recipe NAME' runs, or show one."""

    show: str | None = _opt(None, "print this recipe's options, expected wall time and validation result")


def load_config_file(path: str) -> dict[str, Any]:
    """Options from a YAML (.yaml/.yml) or TOML (.toml) file; keys are the flag names with underscores.

    :param path: the file
    """
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file {path} does not exist")
    try:
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"config file {path} is {describe_not_utf8(p)}") from None
    try:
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
            raise ConfigError(f"config file {path}: expected .yaml, .yml or .toml")
    except ConfigError:
        raise
    except Exception as exc:  # yaml.YAMLError, tomllib.TOMLDecodeError: one line with the parser's own position
        raise ConfigError(f"config file {path} cannot be parsed: {' '.join(str(exc).split())}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path}: expected a mapping of option names to values")
    return {str(k).replace("-", "_"): v for k, v in data.items()}


def add_arguments(parser: argparse.ArgumentParser, cls: type) -> None:
    """One flag per dataclass field, with its help text and default."""
    hints = get_type_hints(cls)
    parser.add_argument("--config", help="YAML or TOML file of options (flags given on the command line win)")
    for f in fields(cls):
        flag = "--" + f.name.replace("_", "-")
        kind = hints[f.name]
        meta = {k: v for k, v in f.metadata.items() if k not in _CHECKS}
        help_text = meta.pop("help")
        aliases = meta.pop("aliases", ())  # old spellings kept working (``data --path`` is ``--data``)
        required = f.default is dataclasses.MISSING
        if kind is bool or kind == (bool | None):
            # a None default means "decided at run time", which the help text itself explains
            shown = "" if f.default is None else f" (default {f.default})"
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=f"{help_text}{shown}")
            continue
        base = {int: int, float: float, int | None: int, float | None: float}.get(kind, str)  # type: ignore[call-overload]
        kw: dict[str, Any] = {"type": base, "default": None}
        kw.update(meta)
        if required:
            parser.add_argument(f.name, help=help_text, **{k: v for k, v in kw.items() if k != "default"})
        else:
            # a None default is explained by the help text itself ("when not given: ..."): shown once, not twice
            shown = "" if f.default is None else f" (default {f.default})"
            parser.add_argument(flag, *aliases, dest=f.name, help=f"{help_text}{shown}", **kw)


def _coerce_file_value(kind: Any, value: Any, where: str) -> Any:
    """A config-file value turned into the field's type the way argparse turns a flag's text, or a ConfigError.

    Strings convert as on the command line (``"2"`` -> 2); a number of the wrong kind does not (1.5 is not an
    integer), and a bool must be an unquoted true or false (a quoted ``"no"`` would otherwise be truthy).
    """
    if kind is bool or kind == (bool | None):
        if isinstance(value, bool) or (value is None and kind is not bool):
            return value
        raise ConfigError(f"{where}: expected true or false (unquoted), got {value!r}")
    if kind in (int | None, float | None):
        if value is None:
            return None
        kind = int if kind == (int | None) else float
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, (int, str)):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        try:
            return int(value)
        except ValueError:
            raise ConfigError(f"{where}: expected an integer, got {value!r}") from None
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float, str)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        try:
            return float(value)
        except ValueError:
            raise ConfigError(f"{where}: expected a number, got {value!r}") from None
    if kind == list[str]:
        items = value if isinstance(value, list) else [value]
        if not all(isinstance(v, str) for v in items):
            raise ConfigError(f"{where}: expected a list of strings, got {value!r}")
        return items
    optional = kind == (str | None)
    if value is None and optional:
        return None
    if isinstance(value, str):
        return value
    raise ConfigError(f"{where}: expected a string{' or null' if optional else ''}, got {value!r}")


def _sources_text(f: dataclasses.Field, value: Any, where: str) -> Any:
    """A file's list of data sources (paths, ``PATH:OPTION`` specs or mappings) as the one string ``--data`` takes."""
    if not f.metadata.get("sources") or not isinstance(value, list):
        return value
    from sb3_psgail.data.sources import format_sources, parse_sources

    try:
        return format_sources(parse_sources(value, where))
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def check_value(f: dataclasses.Field, value: Any, where: str) -> None:
    """The checks of a field's metadata (choices, min, max, even; floats finite), shared by flags and config files.

    :param f: the dataclass field
    :param value: its value, already of the field's type
    :param where: how the user gave it, for the message (``--iterations``, ``'iterations' in run.yaml``)
    """
    meta = f.metadata
    if value is None:
        return
    if "choices" in meta and value not in meta["choices"]:
        raise ConfigError(f"{where}: expected one of {', '.join(map(str, meta['choices']))}, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{where}: expected a finite number, got {value}")
    if "min" in meta:
        low = meta["min"]
        if value < low or (meta.get("min_open") and value == low):
            raise ConfigError(f"{where}: expected a value {'>' if meta.get('min_open') else '>='} {low}, got {value}")
    if "max" in meta and value > meta["max"]:
        raise ConfigError(f"{where}: expected a value <= {meta['max']}, got {value}")
    if meta.get("even") and value % 2 != 0:
        raise ConfigError(f"{where}: expected an even number, got {value}")
    if meta.get("sources"):
        from sb3_psgail.data.sources import parse_sources

        try:
            parse_sources(value, where)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None


def build_args(cls: type[T], namespace: argparse.Namespace) -> T:
    """Dataclass from defaults, then the config file, then the flags given; every given value is checked the same
    way, whichever source it came from, and a bad one raises a :class:`ConfigError` naming the flag or the file key.
    """
    by_name = {f.name: f for f in fields(cls)}  # type: ignore[arg-type]
    hints = get_type_hints(cls)
    values: dict[str, Any] = {}
    where: dict[str, str] = {}
    config = getattr(namespace, "config", None)
    from_file: dict[str, Any] = load_config_file(config) if config else {}
    recipe_name = getattr(namespace, "recipe", None) or from_file.get("recipe")
    if "recipe" in by_name and recipe_name:
        # lowest priority after the defaults: the config file and the flags override the recipe's options
        for name, v in recipe_values(str(recipe_name)).items():
            if name not in by_name:
                raise ConfigError(f"recipe {recipe_name}: unknown train option {name!r}; known: {', '.join(sorted(by_name))}")
            where[name] = f"{name!r} in recipe {recipe_name}"
            values[name] = _coerce_file_value(hints[name], _sources_text(by_name[name], v, where[name]), where[name])
    if config:
        for f in fields(cls):  # type: ignore[arg-type]
            for alias in f.metadata.get("aliases", ()):  # a config file may use the old spelling too (``path:``)
                old = alias.lstrip("-").replace("-", "_")
                if old in from_file and f.name not in from_file:
                    from_file[f.name] = from_file.pop(old)
        unknown = sorted(set(from_file) - set(by_name))
        if unknown:
            raise ConfigError(f"unknown option(s) in {config}: {', '.join(unknown)}; known: {', '.join(sorted(by_name))}")
        for name, v in from_file.items():
            where[name] = f"{name!r} in {config}"
            values[name] = _coerce_file_value(hints[name], _sources_text(by_name[name], v, where[name]), where[name])
    for name in by_name:
        v = getattr(namespace, name, None)
        if v is not None:
            values[name] = v
            where[name] = "--" + name.replace("_", "-")
    for name, v in values.items():
        check_value(by_name[name], v, where[name])
    return cls(**values)


def recipe_values(name: str) -> dict[str, Any]:
    """The ``train`` options of a recipe (see :mod:`sb3_psgail.recipes`), or a :class:`ConfigError`.

    :param name: a recipe's name or the path of a recipe file
    """
    from sb3_psgail.recipes import get_recipe

    try:
        return dict(get_recipe(name).train)
    except (ValueError, FileNotFoundError) as exc:
        raise ConfigError(f"--recipe: {exc}") from exc


def dump_args(args: Any, path: Path, extra: dict[str, Any] | None = None) -> None:
    """Write the whole configuration next to the results, as JSON, atomically (a temporary file renamed over it).

    :param args: the command's arguments (a dataclass)
    :param path: the file
    :param extra: more keys to record beside the arguments (train's split and verdict protocol)
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps({**dataclasses.asdict(args), **(extra or {})}, indent=2, sort_keys=True, default=str))
