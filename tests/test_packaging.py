"""Packaging: the core install imports every module, and each optional feature without its extra says which to install.

Two checks. ``.ci/check_install.py`` runs in a subprocess with the optional packages hidden by a meta-path finder, as
in a core install (``.ci/run`` also runs it in real core and wheel venvs). And a static one, in the manner of
``deptry``: every third-party import in ``sb3_psgail`` is a declared dependency, a core one unless it is imported
lazily behind an extra.
"""

from __future__ import annotations

import ast
import importlib.metadata
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from sb3_psgail.cli import main as cli_main
from sb3_psgail.cli import train as cli_train
from sb3_psgail.extras import EXTRAS, MissingExtraError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "sb3_psgail"
CHECK = ROOT / ".ci" / "check_install.py"


def _normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _requirement_name(req: str) -> str:
    match = re.match(r"[A-Za-z0-9][A-Za-z0-9._-]*", req)
    assert match, f"pyproject.toml: cannot read a distribution name from {req!r}"
    return _normalise(match.group(0))


@pytest.fixture(scope="module")
def project() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _run_check(*blocked: str, tmp_path: Path) -> dict:
    # PYTHONPATH: this checkout's package, whichever copy the venv has installed
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, str(CHECK), "--block", *blocked], capture_output=True, text=True, cwd=tmp_path, env=env
    )
    assert proc.stdout, f"check_install.py printed nothing; stderr:\n{proc.stderr[-3000:]}"
    report = json.loads(proc.stdout)
    assert Path(report["location"]) == PACKAGE, "the subprocess imported another copy of sb3_psgail"
    assert proc.returncode == 0 and report["ok"], "\n".join(report["failures"])
    return report


def test_every_module_imports_without_optional_packages(tmp_path):
    report = _run_check(*EXTRAS, tmp_path=tmp_path)
    # walk_packages yields every package and module below sb3_psgail: one per .py file but the top __init__
    assert report["modules"] == len(list(PACKAGE.rglob("*.py"))) - 1
    expected = {"plot": "viz", "gif": "viz", "mp4": "video", "ray_env": "ray", "sweep": "ray"}
    expected |= {"imitation": "imitation", "cli_tensorboard": "tensorboard"}
    assert set(report["features"]) == set(expected)
    for feature, extra in expected.items():
        assert f'pip install "sb3-psgail[{extra}]"' in report["features"][feature], feature


def test_mp4_without_ffmpeg_names_the_video_extra(tmp_path):
    pytest.importorskip("imageio", reason="the 'viz' extra is not installed")
    report = _run_check("imageio_ffmpeg", tmp_path=tmp_path)
    assert 'pip install "sb3-psgail[video]"' in report["features"]["mp4"]
    assert report["features"]["gif"] == "available (not probed)"


def test_extras_table_matches_pyproject(project):
    optional = {extra: {_requirement_name(r) for r in reqs} for extra, reqs in project["optional-dependencies"].items()}
    for module, (dist, extra) in EXTRAS.items():
        assert extra in optional, f"EXTRAS[{module!r}] names extra {extra!r}, which pyproject.toml does not define"
        assert _normalise(dist) in optional[extra], f"extra {extra!r} of pyproject.toml does not install {dist}"


def _runtime_imports(tree: ast.Module) -> list[tuple[str, int, bool]]:
    """(top-level module, line, imported lazily inside a function) of each absolute import that runs at run time."""
    found: list[tuple[str, int, bool]] = []

    def visit(node: ast.AST, lazy: bool) -> None:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for stmt in node.orelse:  # only the else branch runs
                visit(stmt, lazy)
            return
        if isinstance(node, ast.Import):
            found.extend((a.name.partition(".")[0], node.lineno, lazy) for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.module.partition(".")[0], node.lineno, lazy))
        lazy = lazy or isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
        for child in ast.iter_child_nodes(node):
            visit(child, lazy)

    visit(tree, False)
    return found


def test_every_import_is_a_declared_dependency(project):
    core = {_requirement_name(r) for r in project["dependencies"]}
    optional = {_requirement_name(r) for reqs in project["optional-dependencies"].values() for r in reqs}
    providers = importlib.metadata.packages_distributions()
    problems = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for top, line, lazy in _runtime_imports(ast.parse(path.read_text(), str(path))):
            if top in sys.stdlib_module_names or top == "sb3_psgail":
                continue
            # not installed here (an extra, or tomli on Python >= 3.11): the module name is the distribution's
            dists = {_normalise(d) for d in providers.get(top, [EXTRAS.get(top, (top, ""))[0]])}
            where = f"{path.relative_to(ROOT)}:{line} imports {top}"
            if dists & core:
                continue
            if not lazy:
                problems.append(f"{where} at import time, but {sorted(dists)} is not a core dependency")
            elif top not in EXTRAS or not dists & optional:
                problems.append(f"{where} lazily, but it is neither a core dependency nor an extra in EXTRAS")
    assert not problems, "\n".join(problems)


def test_train_tensorboard_default_follows_the_install(monkeypatch, capsys):
    monkeypatch.setattr(cli_train, "is_available", lambda module: False)
    assert cli_train._use_tensorboard(None) is False
    assert 'pip install "sb3-psgail[tensorboard]"' in capsys.readouterr().err
    assert cli_train._use_tensorboard(False) is False
    with pytest.raises(MissingExtraError, match=r"sb3-psgail\[tensorboard\]"):
        cli_train._use_tensorboard(True)
    monkeypatch.setattr(cli_train, "is_available", lambda module: True)
    assert cli_train._use_tensorboard(None) is True


def test_lower_bounds_are_the_versions_ci_installs(project):
    pins = {}
    for line in (ROOT / ".ci" / "minimum.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, _, version = line.partition("==")
            pins[_normalise(name)] = version.strip()
    extras = [r for extra, reqs in project["optional-dependencies"].items() if extra != "dev" for r in reqs]
    bounds = {}
    for req in project["dependencies"] + extras:
        if ";" in req:  # a marker that CI's Python does not meet (tomli, Python 3.10)
            continue
        match = re.search(r">=\s*([^,\s]+)", req)
        assert match, f"pyproject.toml: {req!r} has no lower bound"
        bounds.setdefault(_requirement_name(req), set()).add(match.group(1))
    # imitation's only release at or above its bound is 1.0.0, which the README's install runs
    untested = {"imitation"}
    for name, versions in bounds.items():
        assert len(versions) == 1, f"{name} has different lower bounds in different extras: {sorted(versions)}"
        if name not in untested:
            assert pins.get(name) == next(iter(versions)), f"{name}>={next(iter(versions))} is not pinned in .ci/minimum.txt"
    assert set(pins) <= set(bounds), f".ci/minimum.txt pins packages without a bound: {sorted(set(pins) - set(bounds))}"


def test_mp4_with_the_video_extra(tmp_path):
    pytest.importorskip("imageio_ffmpeg", reason="the 'video' extra is not installed")
    import numpy as np

    from sb3_psgail.evaluation import write_video

    frames = np.zeros((3, 16, 16, 3), dtype=np.uint8)
    frames[1:, 4:12, 4:12] = 255
    path = write_video(frames, tmp_path / "clip.mp4", fps=10)
    assert path.read_bytes()[4:8] == b"ftyp"  # an MP4 container, not an empty or GIF file


def test_train_writes_tensorboard_logs_by_default_when_installed(tmp_path):
    pytest.importorskip("tensorboard", reason="the 'tensorboard' extra is not installed")
    out = tmp_path / "run"
    tiny = ["--iterations", "1", "--n-slots", "4", "--n-steps", "16", "--horizon", "16", "--agents-per-scene", "2"]
    tiny += ["--curriculum-max", "4", "--disc-epochs", "1", "--disc-batch-size", "64"]
    assert cli_main.main(["train", "--output", str(out), *tiny, "--no-progress-bar", "--verbose", "0"]) == 0
    assert json.loads((out / "config.json").read_text())["tensorboard"] is True
    assert list(out.glob("tb/**/events.out.tfevents.*")), "no TensorBoard event file under OUTPUT/tb"


def test_every_test_that_ci_packaging_names_exists():
    # .ci/packaging runs tests by node id at the lower bounds; a renamed test would fail CI only at that late step
    script = (Path(__file__).resolve().parents[1] / ".ci" / "packaging").read_text()
    ids = [m.strip('"') for m in re.findall(r'"?tests/[^\s"\\]+"?', script)]
    assert ids, ".ci/packaging names no tests"
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:randomly", *ids],
        capture_output=True,
        text=True,
        cwd=Path(__file__).resolve().parents[1],
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
