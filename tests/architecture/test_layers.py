"""The layering promises: the simulator and the loaders import without torch."""

from __future__ import annotations

import ast
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "sb3_psgail"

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


def _module_all(tree: ast.Module) -> tuple[list[str] | None, set[str], set[str]]:
    """``__all__`` (None if absent), the names the module defines and the names it imports, at its top level."""
    names: list[str] | None = None
    defined: set[str] = set()
    imported: set[str] = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            defined.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            for target in node.targets if isinstance(node, ast.Assign) else [node.target]:
                defined |= {n.id for n in ast.walk(target) if isinstance(n, ast.Name)}
                if isinstance(target, ast.Name) and target.id == "__all__":
                    names = list(ast.literal_eval(node.value))
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            imported |= {a.asname or a.name for a in node.names}
    return names, defined, imported


def test_all_names_only_what_the_module_defines() -> None:
    """A module's ``__all__`` lists its own names; only a package's ``__init__`` gathers names from its modules."""
    wrong = []
    for path in sorted(PACKAGE.rglob("*.py")):
        names, defined, imported = _module_all(ast.parse(path.read_text(encoding="utf-8")))
        if names is None or "__getattr__" in defined:  # the root package's names load lazily
            continue
        allowed = defined | imported if path.name == "__init__.py" else defined
        wrong += [f"{path.relative_to(PACKAGE)}: {name}" for name in names if name not in allowed]
    assert not wrong, f"__all__ names what the module does not define: {wrong}"
