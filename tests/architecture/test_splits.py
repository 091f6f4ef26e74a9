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
    "sb3_psgail.adversarial.critic": [
        ("sb3_psgail.adversarial.critic.network", ["WGANGPCritic", "UniformDropout", "gradient_penalty", "_check_samples"]),
        ("sb3_psgail.adversarial.critic.fused_gradients", ["_relu_mlp_layers", "_relu_mlp_update_grads"]),
        ("sb3_psgail.adversarial.critic.trainer", ["CriticTrainer", "compute_critic_stats", "_float32_matmul_precision"]),
    ],
    "sb3_psgail.trpo_recurrent.trpo_recurrent": [
        ("sb3_psgail.common.recurrent.parameters", ["actor_parameters", "critic_parameters"]),
    ],
    "sb3_psgail.cli.main": [
        ("sb3_psgail.cli.train", ["run_train", "resume_args", "value_batch_size", "make_env"]),
        ("sb3_psgail.cli.train", ["TrainingInterrupted", "_use_tensorboard"]),
        ("sb3_psgail.cli.data_commands", ["load_data", "run_data", "_load"]),
    ],
    "sb3_psgail.data.commonroad": [
        ("sb3_psgail.data.commonroad_lanes", ["Lanelet", "lanelet_chains", "build_roadway", "MAX_SUCCESSOR_GAP"]),
        ("sb3_psgail.data.commonroad_lanes", ["JOIN_TOLERANCE"]),
    ],
    "sb3_psgail.adversarial.trainer": [
        ("sb3_psgail.adversarial.inputs", ["demonstration_arrays", "demonstration_sequences", "unwrap_driving_env"]),
    ],
}


@pytest.mark.parametrize("old", sorted(MOVED))
def test_split_modules_keep_their_names(old: str) -> None:
    old_module = importlib.import_module(old)
    for new, names in MOVED[old]:
        new_module = importlib.import_module(new)
        for name in names:
            assert getattr(old_module, name) is getattr(new_module, name), f"{old}.{name} is not {new}.{name}"
