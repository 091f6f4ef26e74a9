"""No module of the package grows past a plain line limit unless a reviewed entry below allows it, with its reason.

A long module is usually two ideas in one file. The limit is a prompt to split, not a rule of style: a module that is
one class whose hooks override a base class together may stay long, and then it is listed here with the reason and a
ceiling, so that it cannot keep growing unnoticed.
"""

from __future__ import annotations

from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[2] / "sb3_psgail"
#: Lines a module may have before it needs an entry in :data:`ALLOWED`.
LIMIT = 520

#: Module (relative to the package) -> (most lines allowed, why it stays in one file).
ALLOWED: dict[str, tuple[int, str]] = {
    "envs/vec_env.py": (
        600,
        "grew with the episodes that follow the data (min_horizon, controllable, scene_weights); its VecEnv plumbing "
        "is in envs/one_world.py; not yet reviewed for a split of the instance sampler out of the VecEnv",
    ),
    "cli/config.py": (
        570,
        "one options dataclass per sub-command with a help text per field (the --help and docs tables), and the one "
        "parser that checks them from flags, config files and recipes alike; a table rather than logic",
    ),
    "sim/simulator.py": (
        550,
        "grew with the cached instance layout of the step path and advance(), the step core the traffic env shares; "
        "not yet reviewed for a split",
    ),
    "trpo_recurrent/trpo_recurrent.py": (
        720,
        "the one RecurrentTRPO class, whose hooks (rollout collection with the truncation bootstrap, the trust-region "
        "step, the value fit) override OnPolicyAlgorithm together, as contrib keeps trpo.py and ppo_recurrent.py whole",
    ),
    "adversarial/trainer.py": (
        660,
        "the one AdversarialTrainer class, most of it its :param: docstring; its helpers already live in inputs.py, "
        "discriminator_interface.py, diagnostics.py, presets.py, bc.py and sequences.py (the window arithmetic of "
        "discriminator_sequence_length, whose rollout hook and buffer windows stay here) and the recorded default epochs",
    ),
    "adversarial/discriminator/trainer.py": (
        565,
        "the one DiscriminatorTrainer class, whose train() holds the hand-written update path (pairs and flat windows) "
        "and the autograd one (any network, GRU windows); not yet reviewed for a split of the update paths out of the loop",
    ),
    "traffic/vec_env.py": (
        540,
        "the one TrafficVecEnv class, whose step, reset and observation share the slot bookkeeping; its VecEnv plumbing "
        "is in envs/one_world.py (shared with DrivingVecEnv)",
    ),
}


def _lines(path: Path) -> int:
    return path.read_text(encoding="utf-8").count("\n")


def test_no_module_is_over_the_limit_unless_allowed() -> None:
    over = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        name = path.relative_to(PACKAGE).as_posix()
        ceiling = ALLOWED.get(name, (LIMIT, ""))[0]
        if _lines(path) > ceiling:
            over[name] = (_lines(path), ceiling)
    assert not over, f"split these modules, or review and raise their entry in ALLOWED (lines, ceiling): {over}"


def test_every_allowed_module_exists_and_still_needs_its_entry() -> None:
    for name, (ceiling, reason) in ALLOWED.items():
        path = PACKAGE / name
        assert path.is_file(), f"ALLOWED names {name}, which is gone: drop the entry"
        assert _lines(path) > LIMIT, f"{name} is back under {LIMIT} lines: drop its entry from ALLOWED"
        assert ceiling > LIMIT and reason, f"the entry of {name} needs a ceiling above {LIMIT} and a reason"
