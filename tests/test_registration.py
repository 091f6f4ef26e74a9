"""The gymnasium ids are registered by ``import sb3_psgail`` alone, without torch, and ``module:id`` works too."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from sb3_psgail._registration import ENV_IDS

ROOT = Path(__file__).resolve().parents[1]


def _run(code: str, tmp_path: Path) -> str:
    """Run ``code`` in a fresh interpreter with this checkout first on the path."""
    env = {"PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "SB3_PSGAIL_CACHE": str(tmp_path / "cache")}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


def test_import_registers_without_torch(tmp_path):
    out = _run(
        "import sys, gymnasium, sb3_psgail\n"
        "print('torch' in sys.modules, 'stable_baselines3' in sys.modules)\n"
        f"print(all(i in gymnasium.registry for i in {sorted(ENV_IDS)!r}))\n",
        tmp_path,
    )
    assert out.split() == ["False", "False", "True"]


@pytest.mark.slow  # four fresh interpreters that import torch and Stable-Baselines3
@pytest.mark.parametrize("prefix", ["", "sb3_psgail:"], ids=["after-import", "module-colon-id"])
@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_make_in_fresh_interpreter(tmp_path, env_id, prefix):
    # a tiny NGSIM file as the data, so that the default synthetic recording is not generated
    from sb3_psgail.testing.scenes import write_random_ngsim_txt

    path = write_random_ngsim_txt(tmp_path / "trajectories-0750am-0805am.txt", n_vehicles=12, frames=40)
    imports = "import gymnasium, sb3_psgail" if prefix == "" else "import gymnasium"
    kwargs = "horizon=20" + (", traffic='constant_velocity'" if "Traffic" in env_id else "")
    out = _run(
        f"{imports}\n"
        f"env = gymnasium.make({prefix + env_id!r}, data={str(path)!r}, {kwargs})\n"
        "obs, _ = env.reset(seed=0)\n"
        "obs, r, term, trunc, info = env.step(env.action_space.sample())\n"
        "print(type(env.unwrapped).__name__, obs.shape)\n",
        tmp_path,
    )
    name = ENV_IDS[env_id].rsplit(":", 1)[1]
    assert out.split()[0] == name
