"""The big-file promise of issue 13: no module over ~500 lines without a reason, and split modules keep their names."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "sb3_psgail"
#: "~500 lines": a module may run a little over before it needs a reason.
LIMIT = 520
#: What a module docstring says when the module is longer on purpose (followed by the reason).
REASON = "Longer than ~500 lines"


def test_no_module_is_over_the_limit_without_a_reason() -> None:
    long = []
    for path in sorted(PACKAGE.rglob("*.py")):
        name = path.relative_to(PACKAGE).as_posix()
        text = path.read_text(encoding="utf-8")
        n_lines = text.count("\n")
        if n_lines <= LIMIT:
            continue
        if REASON not in (ast.get_docstring(ast.parse(text)) or ""):
            long.append(f"{name}: {n_lines} lines")
    assert not long, f"split these modules or state why in their docstring ({REASON!r} ...): {long}"


# old module -> (new module, names that moved there and must still import from the old one)
MOVED = {
    "sb3_psgail.adversarial.discriminator": [
        ("sb3_psgail.adversarial.discriminator.network", ["WGANGPDiscriminator", "UniformDropout", "gradient_penalty"]),
        ("sb3_psgail.adversarial.discriminator.trainer", ["DiscriminatorTrainer", "compute_discriminator_stats"]),
    ],
    "sb3_psgail.data.commonroad": [
        ("sb3_psgail.data.commonroad_lanes", ["Lanelet", "lanelet_chains", "build_roadway", "MAX_SUCCESSOR_GAP"]),
        ("sb3_psgail.data.commonroad_lanes", ["JOIN_TOLERANCE"]),
    ],
}


@pytest.mark.parametrize("old", sorted(MOVED))
def test_split_modules_keep_their_names(old: str) -> None:
    old_module = importlib.import_module(old)
    for new, names in MOVED[old]:
        new_module = importlib.import_module(new)
        for name in names:
            assert getattr(old_module, name) is getattr(new_module, name), f"{old}.{name} is not {new}.{name}"
