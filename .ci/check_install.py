"""Check an installed sb3-psgail: every module imports, the package data is there, and each optional feature whose
extra is missing fails with one line naming that extra.

Run by ``.ci/run`` in the core and the wheel venvs (where the optional packages are really absent) and by
``tests/test_packaging.py`` with ``--block`` (where they are installed but hidden). Prints one JSON object; exits 1 if
any check failed.

    python .ci/check_install.py [--block MODULE ...] [--installed]
"""

from __future__ import annotations

import argparse
import importlib
import importlib.abc
import importlib.resources
import json
import pkgutil
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any


class _Blocker(importlib.abc.MetaPathFinder):
    """Makes the named top-level modules (and their submodules) unimportable, as if they were not installed."""

    def __init__(self, blocked: Sequence[str]) -> None:
        self.blocked = frozenset(blocked)

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> None:
        if fullname.partition(".")[0] in self.blocked:
            raise ModuleNotFoundError(f"No module named {fullname!r} (blocked by check_install.py)", name=fullname)
        return None


def _probes(tmp: Path) -> list[tuple[str, tuple[str, ...], Callable[[], object]]]:
    """(feature, optional modules it needs in import order, a call that uses it)."""
    import numpy as np
    import pandas as pd

    from sb3_psgail.cli.main import main
    from sb3_psgail.envs.ray_env import make_ray_vec_env
    from sb3_psgail.evaluation import EvaluationResult, plot_emergent_rates, write_video
    from sb3_psgail.experiments.sweep import run_seed_sweep
    from sb3_psgail.experts.demonstrations import to_imitation_trajectories
    from sb3_psgail.testing.scenes import make_straight_road_scene

    frames = np.zeros((2, 8, 8, 3), dtype=np.uint8)
    result = EvaluationResult("m", pd.DataFrame(), rates={}, expert_rates={}, mean_rmse={})
    scene = make_straight_road_scene(3, 20, np.random.default_rng(0))
    return [
        ("plot", ("matplotlib",), lambda: plot_emergent_rates(result, tmp / "fig.png")),
        ("gif", ("imageio",), lambda: write_video(frames, tmp / "a.gif")),
        ("mp4", ("imageio_ffmpeg", "imageio"), lambda: write_video(frames, tmp / "a.mp4")),
        ("ray_env", ("ray",), lambda: make_ray_vec_env([scene], n_slots=2, n_workers=1)),
        ("sweep", ("ray",), lambda: run_seed_sweep(["psgail"], [0], [scene], total_timesteps=8, output_dir=tmp / "s")),
        ("imitation", ("imitation",), lambda: to_imitation_trajectories([])),
        ("cli_tensorboard", ("tensorboard",), lambda: main(["train", "--tensorboard", "--output", str(tmp / "run")])),
    ]


def _absent(module: str, blocked: Sequence[str]) -> bool:
    if module in blocked:
        return True
    try:
        importlib.import_module(module)
    except ImportError:
        return True
    return False


def check(blocked: Sequence[str], installed: bool) -> dict[str, Any]:
    """Run every check; see the module docstring.

    :param blocked: top-level modules to hide before importing anything
    :param installed: also require that sb3_psgail is imported from site-packages, not from a source tree
    :return: ``{"ok": bool, "failures": [...], "modules": n, "features": {name: outcome}}``
    """
    if blocked:
        sys.meta_path.insert(0, _Blocker(blocked))
    failures: list[str] = []
    import sb3_psgail
    from sb3_psgail.extras import EXTRAS

    location = Path(sb3_psgail.__file__).resolve().parent
    if installed and "site-packages" not in location.parts:
        failures.append(f"sb3_psgail was imported from {location}, not from an installed copy")
    # package data: what the wheel and sdist must carry
    files = importlib.resources.files("sb3_psgail")
    for name in ("version.txt", "py.typed"):
        if not files.joinpath(name).is_file():
            failures.append(f"package data {name} is missing from {location}")
    names = [m.name for m in pkgutil.walk_packages(sb3_psgail.__path__, "sb3_psgail.")]
    for name in names:
        try:
            importlib.import_module(name)
        except Exception as exc:
            failures.append(f"import {name}: {type(exc).__name__}: {exc}")
    features: dict[str, str] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for feature, needs, call in _probes(Path(tmp)):
            missing = [m for m in needs if _absent(m, blocked)]
            if not missing:
                features[feature] = "available (not probed)"
                continue
            want = f'pip install "sb3-psgail[{EXTRAS[missing[0]][1]}]"'
            try:
                call()
            except (ImportError, SystemExit) as exc:
                message = str(exc)
            else:
                message = "(no error)"
            features[feature] = message
            if want not in message or "\n" in message:
                failures.append(f"{feature} without {missing[0]}: expected one line naming {want!r}, got {message!r}")
    return {"ok": not failures, "failures": failures, "modules": len(names), "location": str(location), "features": features}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--block", nargs="*", default=[], help="top-level modules to hide, as if not installed")
    parser.add_argument("--installed", action="store_true", help="sb3_psgail must come from site-packages")
    ns = parser.parse_args(argv)
    report = check(ns.block, ns.installed)
    print(json.dumps(report, indent=2))
    named = sum('pip install "sb3-psgail[' in v for v in report["features"].values())
    verdict = "ok" if report["ok"] else f"{len(report['failures'])} FAILED: " + "; ".join(report["failures"])
    summary = f"{report['modules']} modules import; {named} optional features name their extra; {verdict}"
    print(f"check_install: {summary}", file=sys.stderr)
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
