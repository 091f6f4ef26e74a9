"""Every example runs, at a tiny budget: the scripts the README shows are the scripts that work."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from sb3_psgail.extras import is_available

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"
US101 = REPO / ".." / "shared" / "data" / "ngsim_us101_commonroad"

#: each example and the arguments that make it tiny (the output goes to a temporary folder)
RUNS = {
    "learn_on_real_data.py": ["--iterations", "1", "--data", str(US101)],
    "curriculum_callback.py": ["--iterations", "3"],
    "psgail_vs_gail.py": ["--iterations", "1"],
    "evaluate_plot_render.py": ["--rollouts", "2"],
    "ray_rollouts.py": ["--iterations", "1", "--workers", "1"],
    "pretrained_driver.py": [],
}
pytestmark = pytest.mark.skipif(not EXAMPLES.is_dir(), reason="examples/ is not part of this installed copy")


def test_every_example_has_a_run():
    shipped = {p.name for p in EXAMPLES.glob("*.py")} - {"train_psgail_synthetic.py", "inspect_us101.py"}
    assert shipped == set(RUNS)


@pytest.mark.parametrize("name", sorted(RUNS))
def test_example_runs(name, tmp_path):
    if name == "learn_on_real_data.py" and not US101.is_dir():
        pytest.skip("needs ../shared/data/ngsim_us101_commonroad")
    if name == "ray_rollouts.py" and not is_available("ray"):
        pytest.skip("needs the 'ray' extra")
    if name in ("psgail_vs_gail.py", "evaluate_plot_render.py", "pretrained_driver.py") and not (
        is_available("matplotlib") and is_available("imageio")
    ):
        pytest.skip("needs the 'viz' extra")
    argv = list(RUNS[name])
    if name == "pretrained_driver.py":
        argv += ["--out", str(tmp_path / "r.gif")]
    elif name not in ("curriculum_callback.py", "ray_rollouts.py"):
        argv += ["--out", str(tmp_path / "out")]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *argv], cwd=REPO, env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-3000:]
    if name == "pretrained_driver.py":
        assert (tmp_path / "r.gif").is_file() and "us101-psgail: psgail trained by recipe us101" in done.stdout
    if name in ("psgail_vs_gail.py", "evaluate_plot_render.py"):
        assert (tmp_path / "out" / "fig1_rmse_vs_horizon.png").is_file()
