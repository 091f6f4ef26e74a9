"""Pretrained drivers: the best committed models, loaded by name.

::

    from sb3_psgail import pretrained

    model = pretrained.load("us101-psgail")             # a PSGAIL model, ready for evaluate() / predict()
    model = pretrained.load("us101-psgail", env=env)    # ... on an env of one's own, to go on training
    pretrained.info("us101-psgail")                     # its recipe, data, commit and validation figures

The command line takes the same names: ``sb3-psgail evaluate --model us101-psgail``, ``render --model us101-psgail``.

Each entry of :data:`PRETRAINED` (the one place that maps a name to its files) names a model zip of a committed
result folder (``benchmarks/results/<run>/``) and, for the ones shipped inside the package, a copy of that zip and a
card (``models/<name>.json``: recipe, data, commit, validation figures) next to this file. :func:`card_from_results`
makes the card from the result folder's JSON, in either of two layouts: the reproduction's (``run.json`` and
``per_model/<model>.json``) and the long-horizon one's (``runs/<model>.json`` with the evaluations ``i80_20s``,
``us101_5s_all`` and ``synthetic_20s_100agents``); a test checks that each shipped card still matches it. Swapping a
driver for a better model is one entry's ``results`` / ``model``, then a new copy of the zip and the card
(``python -m sb3_psgail.pretrained NAME`` rewrites both); adding one is one more entry::

    PRETRAINED["us101-i80-gail"] = PretrainedDriver(
        name="us101-i80-gail", algo="gail", recipe="us101-i80-long",
        results="benchmarks/results/long_horizon_v3", model="models/gail_seed0.zip", shipped=False,
    )

A driver that is not shipped loads from a checkout of the repository (its result folder must be there).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: folder of the shipped model zips and their cards
MODELS_DIR = Path(__file__).resolve().parent / "models"
#: the repository root, when this package runs from a checkout (result folders are not part of the wheel)
REPO_ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class PretrainedDriver:
    """One pretrained driver.

    :param name: the name :func:`load` and ``--model`` take
    :param algo: ``psgail``, ``gail`` or ``rail`` (the class that loads the zip)
    :param recipe: the recipe (``sb3-psgail recipes``) whose settings trained it
    :param results: the committed result folder, relative to the repository root
    :param model: the model zip inside ``results``
    :param shipped: whether a copy of the zip and its card ship inside the package (``models/<name>.zip``)
    """

    name: str
    algo: str
    recipe: str
    results: str
    model: str
    shipped: bool = True

    @property
    def shipped_zip(self) -> Path:
        return MODELS_DIR / f"{self.name}.zip"

    @property
    def shipped_card(self) -> Path:
        return MODELS_DIR / f"{self.name}.json"

    @property
    def results_zip(self) -> Path:
        return REPO_ROOT / self.results / self.model


#: the drivers by name
PRETRAINED: dict[str, PretrainedDriver] = {
    "us101-psgail": PretrainedDriver(
        name="us101-psgail",
        algo="psgail",
        recipe="us101",
        results="benchmarks/results/reproduce_small_v2_full",
        model="models/psgail_seed0.zip",
    ),
    "us101-gail": PretrainedDriver(
        name="us101-gail",
        algo="gail",
        recipe="us101-gail",
        results="benchmarks/results/reproduce_small_v2_full",
        model="models/gail_seed0.zip",
    ),
    # both roads: the RAIL seed of the long-horizon reproduction v6 with the lowest US-101 position RMSE at 5 s (5.51 m;
    # I-80 at 20 s: 5.6 m), by PS-GAIL's rule
    "us101-i80-rail": PretrainedDriver(
        name="us101-i80-rail",
        algo="rail",
        recipe="us101-i80-long",
        results="benchmarks/results/long_horizon_v6_recdisc4",
        model="models/rail_seed1.zip",
    ),
    # both roads: the PS-GAIL seed of v6 with the lowest US-101 position RMSE at 5 s (5.15 m; I-80 at 20 s: 4.7 m)
    "us101-i80-psgail": PretrainedDriver(
        name="us101-i80-psgail",
        algo="psgail",
        recipe="us101-i80-long",
        results="benchmarks/results/long_horizon_v6_recdisc4",
        model="models/psgail_seed2.zip",
    ),
}


def _entry(name: str) -> PretrainedDriver:
    if name not in PRETRAINED:
        raise ValueError(f"unknown pretrained driver {name!r}; known: {', '.join(sorted(PRETRAINED))}")
    return PRETRAINED[name]


def load_pretrained_path(name: str) -> Path:
    """The model zip of a pretrained driver: the shipped copy, else the result folder's (a checkout).

    :param name: a key of :data:`PRETRAINED`
    :raises FileNotFoundError: neither is there
    """
    entry = _entry(name)
    for path in (entry.shipped_zip, entry.results_zip):
        if path.is_file():
            return path
    raise FileNotFoundError(
        f"pretrained driver {name!r} is not shipped in this installation and {entry.results_zip} is absent: it loads "
        "from a checkout of the sb3-psgail repository"
    )


def load(name: str, env: Any = None, device: str = "cpu", **kwargs: Any) -> Any:
    """Load a pretrained driver by name.

    :param name: a key of :data:`PRETRAINED` (``us101-psgail``, ``us101-gail``, ``us101-i80-rail``, ``us101-i80-psgail``)
    :param env: an env to continue training on (optional; evaluation needs none)
    :param device: torch device
    :param kwargs: passed on to the class's ``load`` (``demonstrations=`` to go on training, SB3 overrides)
    :return: the model (a :class:`~sb3_psgail.adversarial.PSGAIL`, :class:`~sb3_psgail.adversarial.GAIL` or
        :class:`~sb3_psgail.adversarial.RAIL`)
    """
    from sb3_psgail.adversarial import GAIL, PSGAIL, RAIL

    entry = _entry(name)
    cls: Any = {"psgail": PSGAIL, "gail": GAIL, "rail": RAIL}[entry.algo]
    return cls.load(load_pretrained_path(name), env=env, device=device, **kwargs)


def card_from_results(name: str, root: Path | None = None) -> dict[str, Any]:
    """A driver's card made from its result folder's JSON: recipe, data, commit, command, validation figures.

    :param name: a key of :data:`PRETRAINED`
    :param root: the repository root (default: this checkout's)
    """
    entry = _entry(name)
    folder = (root or REPO_ROOT) / entry.results
    if not (folder / "run.json").is_file() and (folder / "runs").is_dir():
        return _card_from_long_horizon(entry, folder)
    run = json.loads((folder / "run.json").read_text())
    stem = Path(entry.model).stem
    record = json.loads((folder / "per_model" / f"{stem}.json").read_text())
    cv = json.loads((folder / "per_model" / "constant_velocity.json").read_text())

    def at_last_horizon(rec: dict[str, Any]) -> tuple[float, float]:
        table = rec["evaluation"]["by_n_controlled"]["all"]["rmse_by_horizon"]
        return float(table["horizon_s"][-1]), float(table["rmse_position"][-1])

    horizon, rmse = at_last_horizon(record)
    _, cv_rmse = at_last_horizon(cv)
    ev = record["evaluation"]["by_n_controlled"]["all"]
    return {
        "name": name,
        "algo": entry.algo,
        "recipe": entry.recipe,
        "results": entry.results,
        "model": entry.model,
        "commit": run["git"]["at_start"]["commit"] if "git" in run else run.get("git_commit"),
        "command": run.get("command"),
        "data": Path(run["config"]["data"]).name,
        "training_seed": record["seed"],
        "n_iterations": record["training"]["n_iterations"],
        "validation": {
            "scenes": [Path(f).name for f in ev["config"]["data_files"]],
            "n_rollouts": ev["config"]["n_rollouts"],
            "horizon_s": horizon,
            "n_controlled": "all",
            "rmse_position": rmse,
            "constant_velocity_rmse_position": cv_rmse,
            "rates": ev["rates"],
            "realism_meta_metric": (ev.get("realism") or {}).get("meta_metric"),
        },
    }


#: the validation protocols of the long-horizon layout, in words
LONG_HORIZON_PROTOCOLS = {
    "i80_20s": "car following on the last 14 I-80 pairs by start time: each follower controlled for 20 s from 0.5 s "
    "after its first frame, its leader replaying, deterministic",
    "us101_5s_all": "the 5 held-out US-101 scenes (sorted file names, every 4th), every vehicle controlled, 5 s, "
    "100 windows, deterministic",
    "synthetic_20s_100agents": "the synthetic long road of generator seed 1 (2 km, on-ramp; never trained on), 100 "
    "agents controlled, 20 s, 4 instances, deterministic",
}


def _long_horizon_data(record: dict[str, Any]) -> str:
    """The training data of a long-horizon run, in words, from the counts its record keeps."""
    counts = record.get("data", {}).get("scenes_per_road", {})
    us, i80 = counts.get("us101"), counts.get("i80")
    settings = record.get("settings", {})
    held = " (the selection recordings held out)" if settings.get("select_every") or settings.get("keep_best") else ""
    return (
        f"ngsim_us101_commonroad ({us if us is not None else 'the'} training scenes) + ngsim_i80_pairs "
        f"({i80 if i80 is not None else 'the'} earliest pairs, followers only){held}"
    )


def _card_from_long_horizon(entry: PretrainedDriver, folder: Path) -> dict[str, Any]:
    """The card of a model of the long-horizon layout (``runs/<model>.json``, ``runs/constant_velocity.json``)."""
    stem = Path(entry.model).stem
    record = json.loads((folder / "runs" / f"{stem}.json").read_text())
    cv = json.loads((folder / "runs" / "constant_velocity.json").read_text())["evaluation"]
    ev = record["evaluation"]
    i80 = ev["i80_20s"]
    # the held-out recordings by file, where the result folder records them (validation_files.json)
    files_record = folder / "validation_files.json"
    files = json.loads(files_record.read_text()) if files_record.is_file() else {}
    validations: dict[str, Any] = {}
    for key, words in LONG_HORIZON_PROTOCOLS.items():
        if key in ev:
            named = {"files": files[key]["files"]} if key in files else {}
            validations[key] = {"protocol": words, **named, **ev[key], "constant_velocity": cv.get(key)}
    return {
        "name": entry.name,
        "algo": entry.algo,
        "recipe": entry.recipe,
        "results": entry.results,
        "model": entry.model,
        "commit": record["provenance"]["commit"],
        "command": record["provenance"]["command"],
        "data": _long_horizon_data(record),
        "training_seed": record["seed"],
        "n_iterations": record["n_iterations"],
        "settings": record["settings"],
        "validation": {
            "protocol": "car_following",
            "scenes": files["i80_20s"]["files"]
            if "i80_20s" in files
            else f"the last {i80['n_rollouts']} I-80 pairs of ngsim_i80_pairs by start time",
            "n_scenes": i80["n_rollouts"],
            "n_rollouts": i80["n_rollouts"],
            "horizon_s": 20.0,
            "n_controlled": "the follower of each pair",
            "rmse_position": i80["rmse_pos_20s"],
            "constant_velocity_rmse_position": cv["i80_20s"]["rmse_pos_20s"],
            "rates": {"collision_frac": i80["collision_frac"], "offroad_frac": i80["offroad_frac"]},
        },
        "validations": validations,
    }


def info(name: str) -> dict[str, Any]:
    """A driver's card: the shipped one, else made from its result folder (a checkout).

    :param name: a key of :data:`PRETRAINED`
    """
    entry = _entry(name)
    if entry.shipped_card.is_file():
        return dict(json.loads(entry.shipped_card.read_text()))
    return card_from_results(name)


def describe(name: str) -> str:
    """A driver's card in one line of words."""
    card = info(name)
    v = card["validation"]
    head = (
        f"{name}: {card['algo']} trained by recipe {card['recipe']} on {card['data']} (commit {str(card['commit'])[:7]}, "
        f"seed {card['training_seed']}, {card['n_iterations']} iterations); validation: position RMSE @{v['horizon_s']:g} s "
        f"{v['rmse_position']:.2f} m against {v['constant_velocity_rmse_position']:.2f} m for constant velocity, "
    )
    if v.get("protocol") == "car_following":
        us = card.get("validations", {}).get("us101_5s_all")
        tail = f"car following on {v['scenes']}"
        if us:
            tail += (
                f"; US-101 @5 s every vehicle controlled {us['rmse_pos_5s']:.2f} m against "
                f"{us['constant_velocity']['rmse_pos_5s']:.2f} m for constant velocity"
            )
        return head + tail
    return head + f"{len(v['scenes'])} held-out scenes, {v['n_rollouts']} rollouts, every vehicle controlled"


def write_shipped(name: str) -> tuple[Path, Path]:
    """Copy a driver's model zip from its result folder into the package and write its card beside it (a checkout).

    :param name: a key of :data:`PRETRAINED`
    :return: the zip and the card written
    """
    import shutil

    from sb3_psgail.common.files import atomic_write_text, partial_path

    entry = _entry(name)
    card = card_from_results(name)
    tmp = partial_path(entry.shipped_zip)
    try:
        shutil.copyfile(entry.results_zip, tmp)
        tmp.replace(entry.shipped_zip)
    finally:
        tmp.unlink(missing_ok=True)
    atomic_write_text(entry.shipped_card, json.dumps(card, indent=2, sort_keys=True) + "\n")
    return entry.shipped_zip, entry.shipped_card


__all__ = [
    "PRETRAINED",
    "PretrainedDriver",
    "card_from_results",
    "describe",
    "info",
    "load",
    "load_pretrained_path",
    "write_shipped",
]
