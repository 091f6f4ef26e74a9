"""The layering promises: the simulator and the loaders import without torch."""

from __future__ import annotations

import subprocess
import sys
import textwrap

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
        "import sb3_psgail.sim.simulator, sb3_psgail.sim.features, sb3_psgail.sim.step_metrics",
        "import sb3_psgail.data; sb3_psgail.data.load_scenes",
        "import sb3_psgail.datatypes",
        "import sb3_psgail.experts",
        "import sb3_psgail.visualization",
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
