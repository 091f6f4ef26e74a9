"""The visualisation package draws the same pixels as the two renderers it replaced (``sim/visualization.py`` and
``evaluation/render.py`` at commit :data:`BASE`), except for the one bug it fixes: a replayed vehicle that a colliding
controlled vehicle overlaps is now red in ``env.render()`` too, as it always was in the videos.

The old code is read from git (``git show BASE:path``) into temporary modules and run side by side with the new one;
where git or the commit is unavailable those tests skip, and :func:`test_frames_match_checksums_of_the_old_renderer`
still pins a few frames to checksums that the old code produced.
"""

from __future__ import annotations

import hashlib
import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path
from types import ModuleType, SimpleNamespace

import numpy as np
import pytest

from sb3_psgail.evaluation import RandomDriver, evaluate
from sb3_psgail.sim.simulator import InstanceSpec, Simulator
from sb3_psgail.visualization import COLLIDING, LOGGED, render_rollout, render_state

#: the last commit whose ``sim/visualization.py`` and ``evaluation/render.py`` were the renderers
BASE = "dfc04fdef1d822d5d0626e797ca18d0942993100"
REPO = Path(__file__).resolve().parents[2]


def _load(name: str, source: str, folder: Path) -> ModuleType:
    path = folder / f"{name}.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # the old render module imports the old visualisation module by this name
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def old(tmp_path_factory: pytest.TempPathFactory):
    """The old ``render_state`` and ``render_rollout``, from commit :data:`BASE`."""
    git = shutil.which("git")
    if git is None or not (REPO / ".git").exists():
        pytest.skip("git or the repository history is not available")
    sources = {}
    for path in ("sb3_psgail/sim/visualization.py", "sb3_psgail/evaluation/render.py"):
        shown = subprocess.run([git, "-C", str(REPO), "show", f"{BASE}:{path}"], capture_output=True, text=True)
        if shown.returncode != 0:
            pytest.skip(f"commit {BASE[:7]} is not in this checkout: {shown.stderr.strip()}")
        sources[path] = shown.stdout
    render_src = sources["sb3_psgail/evaluation/render.py"]
    assert render_src.count("from sb3_psgail.sim.visualization import") == 1
    render_src = render_src.replace("from sb3_psgail.sim.visualization import", "from _old_sim_visualization import")
    # the module the old code imported ``require`` from was renamed; the function is the same
    render_src = render_src.replace("from sb3_psgail.common.extras import", "from sb3_psgail.extras import")
    folder = tmp_path_factory.mktemp("old_renderers")
    try:
        viz = _load("_old_sim_visualization", sources["sb3_psgail/sim/visualization.py"], folder)
        render = _load("_old_evaluation_render", render_src, folder)
        yield SimpleNamespace(render_state=viz.render_state, render_rollout=render.render_rollout)
    finally:
        sys.modules.pop("_old_sim_visualization", None)
        sys.modules.pop("_old_evaluation_render", None)


def _colours(pixels: np.ndarray) -> set[tuple[int, ...]]:
    return {tuple(c) for c in pixels.tolist()}


@pytest.mark.parametrize("size", [dict(), dict(width=333, height=121, view_length=75.0, legend=False)], ids=["default", "odd"])
@pytest.mark.parametrize("k", [0, 1], ids=["us101-1", "us101-4"])
def test_state_frames_match_the_old_renderer(real_scenes, old, k, size) -> None:
    sim = Simulator(real_scenes)
    cand = sim.window_candidates(k, 10, 30, 0)
    state, result = sim.reset([InstanceSpec(k, 10, cand[:5], 30)])
    n = len(state.controlled)
    for step in range(15):  # the controlled vehicles speed up and drift sideways: some collide (us101-4 at step 13)
        if step in (0, 4, 8, 12, 13, 14):
            new_img, old_img = render_state(sim, state, 0, **size), old.render_state(sim, state, 0, **size)
            differ = (new_img != old_img).any(axis=-1)
            if not result.is_colliding.any():
                np.testing.assert_array_equal(new_img, old_img, err_msg=f"step {step}")
            elif differ.any():  # the fix: vehicles hit by a colliding one turn from grey to red, nothing else moves
                assert _colours(old_img[differ]) == {LOGGED} and _colours(new_img[differ]) == {COLLIDING}, step
        state, result = sim.step(state, np.full(n, 3.0), np.full(n, 0.1 * (-1) ** k))


def test_rollout_frames_match_the_old_renderer(real_scenes, old) -> None:
    df = evaluate(RandomDriver(), real_scenes, n_controlled=4, n_rollouts=3, horizon=40, seed=1)
    crash = int(df.loc[df["is_colliding"], "rollout"].min())  # a rollout with collisions: their red is compared too
    odd = dict(width=321, height=149, view_length=90.0, show_ghosts=False)
    for rollout, kwargs in ((crash, {}), ((crash + 1) % 3, odd)):
        np.testing.assert_array_equal(
            render_rollout(df, real_scenes, rollout, **kwargs), old.render_rollout(df, real_scenes, rollout, **kwargs)
        )


def _sha256(img: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(img).tobytes()).hexdigest()


#: sha256 of the frames below as the old code (commit BASE, numpy 2.4.6, x86-64) drew them with
#: ``_old_sim_visualization.render_state`` loaded as in :func:`old`
OLD_CHECKSUMS = {
    "hand": "75fbd9964303c82b1cc03a4289171b943a3c450a2de5afe23432908a75f45193",
    "us101-1": "6239950be2eb9b00ffe8ab4d850b13f8b4fe67f4cbc6171e9283ae21b3b5bfa5",
    "us101-4": "5a3261b6d1c06a51f9c571bfeffd45818609e3668bbb24d9ffc030eb18d422d5",
}


@pytest.mark.parametrize("frame", sorted(OLD_CHECKSUMS))
def test_frames_match_checksums_of_the_old_renderer(request, make_scene, two_cars, frame) -> None:
    if frame == "hand":
        sim = Simulator([make_scene(*two_cars(collide=False))])
        state, _ = sim.reset([InstanceSpec(0, 5, np.array([0]), 10)])
        img = render_state(sim, state, 0, width=400, height=160, view_length=60.0)
    else:
        sim = Simulator(request.getfixturevalue("real_scenes"))
        k = ["us101-1", "us101-4"].index(frame)
        state, _ = sim.reset([InstanceSpec(k, 10, sim.window_candidates(k, 10, 30, 0)[:5], 30)])
        img = render_state(sim, state, 0)
    assert _sha256(img) == OLD_CHECKSUMS[frame]
