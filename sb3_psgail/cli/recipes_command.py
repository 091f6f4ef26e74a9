"""``sb3-psgail recipes``: the named training configurations that ``train --recipe NAME`` runs."""

from __future__ import annotations

import textwrap

from sb3_psgail.cli.config import ConfigError, RecipesArgs


def recipes_command(args: RecipesArgs) -> None:
    """List every recipe (name, version, what it trains, expected time and result), or show one in full."""
    from sb3_psgail.recipes import get_recipe, list_recipes

    if args.show:
        try:
            recipe = get_recipe(args.show)
        except (ValueError, FileNotFoundError) as exc:
            raise ConfigError(str(exc)) from exc
        print(f"{recipe.name} (version {recipe.version}): {recipe.description}")
        print(f"  data: {recipe.data or 'the embedded synthetic traffic'}")
        print(f"  wall time on 2 cores: {recipe.wall_time}")
        print(f"  validation: {recipe.validation}")
        if recipe.source:
            print(f"  measured in: {recipe.source}")
        print("  options:")
        for key, value in recipe.train.items():
            print(f"    --{key.replace('_', '-')} {value}")
        return
    for recipe in list_recipes().values():
        print(f"{recipe.name}  (v{recipe.version})")
        for label, text in (("", recipe.description), ("time: ", recipe.wall_time), ("result: ", recipe.validation)):
            print(textwrap.fill(label + text, width=110, initial_indent="    ", subsequent_indent="      "))
    print("run one: sb3-psgail train --recipe NAME [--data PATH]   (flags override the recipe; --show NAME for its options)")
