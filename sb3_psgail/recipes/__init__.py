"""Recipes: named, versioned training configurations of ``sb3-psgail train``, like rl-zoo's hyperparameter files.

A recipe is a YAML file with a name, a version, what it trains on, how long it takes and what it gave when it was
measured, and the ``train`` options it sets::

    name: us101
    version: 1
    description: PS-GAIL on the NGSIM US-101 scenes ...
    data: NGSIM US-101 CommonRoad folder (--data is required)
    expected:
      wall_time: ...
      validation: ...
      source: benchmarks/results/.../SUMMARY.md
    train:
      algo: psgail
      iterations: 300
      ...

``sb3-psgail recipes`` lists them and ``sb3-psgail train --recipe NAME [--data PATH]`` runs one; options given on
the command line (or in ``--config``) win over the recipe's. The recipes shipped with the package are the YAML files
of this folder; :func:`register_recipe` adds a file or a mapping of one's own under a new name.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: folder of the recipes shipped with the package
RECIPE_DIR = Path(__file__).resolve().parent
#: keys a recipe file may have (``train`` holds the options)
RECIPE_KEYS = ("name", "version", "description", "data", "expected", "train")
#: keys of a recipe's ``expected`` block
EXPECTED_KEYS = ("wall_time", "validation", "source")


@dataclass(frozen=True)
class Recipe:
    """One named training configuration.

    :param name: the name ``--recipe`` takes
    :param version: bumped whenever ``train`` changes, so a result names the settings that gave it
    :param description: one or two sentences: what it trains, on what
    :param data: what ``--data`` should be ("" when the recipe runs on the embedded synthetic traffic)
    :param train: ``train`` options (flag names with underscores) and their values
    :param wall_time: expected wall time on 2 cores, in words, or "not yet measured"
    :param validation: expected validation result, in words, or "not yet measured"
    :param source: the committed result folder or file the two figures come from ("" when not measured)
    :param path: the file it was read from (None for a mapping registered in Python)
    """

    name: str
    version: int
    description: str
    data: str
    train: Mapping[str, Any]
    wall_time: str = "not yet measured"
    validation: str = "not yet measured"
    source: str = ""
    path: Path | None = field(default=None, compare=False)

    @property
    def needs_data(self) -> bool:
        """Whether the recipe trains on recordings the user must name with ``--data``."""
        return bool(self.data) and "data" not in self.train

    def as_dict(self) -> dict[str, Any]:
        """The recipe as plain data (what ``config.json`` records)."""
        d = dataclasses.asdict(self)
        d["train"] = dict(self.train)
        d["path"] = str(self.path) if self.path is not None else None
        return d


def recipe_from_mapping(raw: Mapping[str, Any], where: str, path: Path | None = None) -> Recipe:
    """A :class:`Recipe` from the contents of a recipe file, checked key by key.

    :param raw: the parsed YAML
    :param where: how to name it in an error (the file's path)
    :param path: the file
    :raises ValueError: a key is unknown or missing, or a value has the wrong type
    """
    if not isinstance(raw, Mapping):
        raise ValueError(f"recipe {where}: expected a mapping with keys {', '.join(RECIPE_KEYS)}")
    unknown = sorted(set(raw) - set(RECIPE_KEYS))
    if unknown:
        raise ValueError(f"recipe {where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(RECIPE_KEYS)}")
    for key in ("name", "version", "train"):
        if key not in raw:
            raise ValueError(f"recipe {where}: the key {key!r} is missing")
    name, version, train = raw["name"], raw["version"], raw["train"]
    if not isinstance(name, str) or not name or any(c.isspace() for c in name):
        raise ValueError(f"recipe {where}: 'name' must be a non-empty word, got {name!r}")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise ValueError(f"recipe {where}: 'version' must be an integer >= 1, got {version!r}")
    if not isinstance(train, Mapping) or not all(isinstance(k, str) for k in train):
        raise ValueError(f"recipe {where}: 'train' must be a mapping of option names to values")
    expected = raw.get("expected") or {}
    if not isinstance(expected, Mapping):
        raise ValueError(f"recipe {where}: 'expected' must be a mapping with keys {', '.join(EXPECTED_KEYS)}")
    bad = sorted(set(expected) - set(EXPECTED_KEYS))
    if bad:
        raise ValueError(f"recipe {where}: unknown key(s) in 'expected': {', '.join(bad)}; known: {', '.join(EXPECTED_KEYS)}")
    texts = {k: expected.get(k) for k in EXPECTED_KEYS}
    for key in ("description", "data"):
        texts[key] = raw.get(key)
    for key, value in texts.items():
        if value is not None and not isinstance(value, str):
            raise ValueError(f"recipe {where}: {key!r} must be text, got {value!r}")
    return Recipe(
        name=name,
        version=version,
        description=" ".join((raw.get("description") or "").split()),
        data=" ".join((raw.get("data") or "").split()),
        train={k.replace("-", "_"): v for k, v in train.items()},
        wall_time=" ".join((expected.get("wall_time") or "not yet measured").split()),
        validation=" ".join((expected.get("validation") or "not yet measured").split()),
        source=expected.get("source") or "",
        path=path,
    )


def read_recipe(path: str | Path) -> Recipe:
    """Read one recipe file.

    :param path: a ``.yaml`` / ``.yml`` file
    :raises FileNotFoundError: there is no such file
    :raises ValueError: it cannot be parsed, or is not a recipe
    """
    import yaml

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"recipe file {p} does not exist")
    try:
        raw = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"recipe {p} cannot be parsed: {' '.join(str(exc).split())}") from exc
    return recipe_from_mapping(raw, str(p), path=p)


#: recipes registered from Python (:func:`register_recipe`), by name; they win over the shipped files
_REGISTERED: dict[str, Recipe] = {}


def _shipped() -> dict[str, Recipe]:
    found: dict[str, Recipe] = {}
    for p in sorted(RECIPE_DIR.glob("*.yaml")):
        recipe = read_recipe(p)
        if recipe.name != p.stem:
            raise ValueError(f"recipe {p}: its name {recipe.name!r} differs from the file name {p.stem!r}")
        found[recipe.name] = recipe
    return found


def list_recipes() -> dict[str, Recipe]:
    """Every recipe by name: the shipped ones, then those registered (which replace a shipped one of their name)."""
    return {**_shipped(), **_REGISTERED}


def get_recipe(name: str) -> Recipe:
    """The recipe of a name, or of a path to a recipe file.

    :param name: a registered name (``sb3-psgail recipes`` lists them) or a ``.yaml`` file
    :raises ValueError: no recipe has that name
    """
    known = list_recipes()
    if name in known:
        return known[name]
    if name.endswith((".yaml", ".yml")):
        return read_recipe(name)
    raise ValueError(f"unknown recipe {name!r}; known: {', '.join(sorted(known))} (or a path to a .yaml recipe file)")


def register_recipe(recipe: Recipe | Mapping[str, Any] | str | Path, *, overwrite: bool = False) -> Recipe:
    """Make a recipe available by name to :func:`get_recipe` and ``--recipe`` (in this process).

    :param recipe: a :class:`Recipe`, a mapping with a recipe file's keys, or the path of a recipe file
    :param overwrite: replace a recipe of the same name (otherwise that is an error)
    :return: the recipe registered
    """
    if isinstance(recipe, (str, Path)):
        recipe = read_recipe(recipe)
    elif not isinstance(recipe, Recipe):
        recipe = recipe_from_mapping(recipe, "given to register_recipe")
    if recipe.name in list_recipes() and not overwrite:
        raise ValueError(f"a recipe named {recipe.name!r} exists already; pass overwrite=True to replace it")
    _REGISTERED[recipe.name] = recipe
    return recipe


__all__ = ["RECIPE_DIR", "Recipe", "get_recipe", "list_recipes", "read_recipe", "recipe_from_mapping", "register_recipe"]
