"""The layering promises: the simulator and the loaders import without torch, and moved modules keep their old paths."""

from __future__ import annotations

import importlib
import subprocess
import sys
import textwrap
import warnings

import pytest

# A meta-path finder that makes every torch / Stable-Baselines3 import fail, as on a machine without them.
_BLOCK = textwrap.dedent(
    """
    import sys
    class _Block:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in {"torch", "stable_baselines3", "sb3_contrib", "gymnasium"}:
                raise ImportError(f"{name} is blocked in this test")
            return None
    sys.meta_path.insert(0, _Block())
    """
)


@pytest.mark.parametrize(
    "statement",
    [
        "import sb3_psgail.sim.simulator, sb3_psgail.sim.features, sb3_psgail.sim.metrics",
        "import sb3_psgail.data; sb3_psgail.data.load_scenes",
        "import sb3_psgail.datatypes",
        "import sb3_psgail.experts",
        "import sb3_psgail.visualization",
        "import sb3_psgail.sim.visualization; assert 'sb3_psgail.visualization' not in sys.modules",
        "import sb3_psgail; sb3_psgail.__version__; sb3_psgail.FEATURE_NAMES",
    ],
)
def test_numpy_layers_import_without_torch(statement: str) -> None:
    code = _BLOCK + statement + "\nassert 'torch' not in sys.modules\n"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr


def test_the_blocker_really_blocks_torch() -> None:
    result = subprocess.run([sys.executable, "-c", _BLOCK + "import sb3_psgail.envs"], capture_output=True, text=True)
    assert result.returncode != 0 and "blocked in this test" in result.stderr


def test_top_level_names_load_lazily() -> None:
    import sb3_psgail
    from sb3_psgail.adversarial import PSGAIL

    assert sb3_psgail.PSGAIL is PSGAIL
    assert "PSGAIL" in dir(sb3_psgail)
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = sb3_psgail.nope  # type: ignore[attr-defined]


MOVED = [
    ("sb3_psgail.data.scene", "sb3_psgail.datatypes.scene", "Scene"),
    ("sb3_psgail.data.errors", "sb3_psgail.datatypes.errors", "DataError"),
    ("sb3_psgail.data.geometry", "sb3_psgail.data.ngsim.geometry", "estimate_roadway"),
    ("sb3_psgail.sim.roadway", "sb3_psgail.datatypes.roadway", "Roadway"),
    ("sb3_psgail.sim.operations", "sb3_psgail.datatypes.operations", "wrap_angle"),
    ("sb3_psgail.common.extras", "sb3_psgail.extras", "require"),
    ("sb3_psgail.data.demonstrations", "sb3_psgail.experts.demonstrations", "extract_demonstrations"),
    ("sb3_psgail.data", "sb3_psgail.experts", "extract_demonstrations"),
    ("sb3_psgail.common.checkpoint", "sb3_psgail.adversarial.checkpoint", "load_checkpoint"),
    ("sb3_psgail.common.sweep", "sb3_psgail.experiments.sweep", "run_seed_sweep"),
    ("sb3_psgail.common.envs", "sb3_psgail.testing.scenes", "make_straight_road_scene"),
    ("sb3_psgail.adversarial.common", "sb3_psgail.adversarial.trainer", "AdversarialTrainer"),
    ("sb3_psgail.adversarial.replay", "sb3_psgail.adversarial.sample_memory", "PolicySampleReplay"),
    ("sb3_psgail.cli.evaluation", "sb3_psgail.cli.evaluation_commands", "evaluate_command"),
]


@pytest.mark.parametrize(("old", "new", "name"), MOVED)
def test_moved_modules_keep_a_deprecated_alias(old: str, new: str, name: str) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        value = getattr(importlib.import_module(old), name)
    assert value is getattr(importlib.import_module(new), name)
    assert any(issubclass(w.category, DeprecationWarning) and new in str(w.message) for w in caught)


def test_alias_names_a_missing_attribute() -> None:
    import sb3_psgail.data.scene as old

    with pytest.raises(AttributeError, match=r"moved to 'sb3_psgail\.datatypes\.scene'"):
        _ = old.NoSuchThing  # type: ignore[attr-defined]
