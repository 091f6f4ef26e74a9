"""The old import paths of the renderers keep working for one release, with a DeprecationWarning, and the simulator
package holds no import of the visualisation package (it sits above the simulator)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

import sb3_psgail.evaluation
import sb3_psgail.visualization as viz

OLD_SIM = (
    "BACKGROUND", "ROAD", "MARKING", "LOGGED", "CONTROLLED", "COLLIDING", "OFFROAD", "GHOST", "TEXT", "LEGEND",
    "Boxes", "RoadRaster", "draw_frame", "draw_legend", "draw_text", "fill_boxes", "render_state", "road_raster",
    "vehicle_colour",
)  # fmt: skip
OLD_RENDER = (
    "COLLIDING", "GHOST", "LOGGED", "TEXT", "Boxes", "draw_frame", "draw_text", "road_raster", "vehicle_colour",
    "render_rollout", "render_rollout_video", "write_video",
)  # fmt: skip


OLD_MODULES = [("sb3_psgail.sim.visualization", OLD_SIM), ("sb3_psgail.evaluation.render", OLD_RENDER)]


@pytest.mark.parametrize(("module", "names"), OLD_MODULES)
def test_old_paths_warn_and_give_the_new_objects(module: str, names: tuple[str, ...]) -> None:
    old = __import__(module, fromlist=["_"])
    for name in names:
        with pytest.warns(
            DeprecationWarning, match=rf"{re.escape(module)}\.{name} moved to sb3_psgail\.visualization\.{name};"
        ):
            value = getattr(old, name)
        assert value is getattr(viz, name), name
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        old.nope  # noqa: B018
    assert set(old.__all__) <= set(names) and set(names) <= set(dir(old))


def test_evaluation_still_exports_the_video_functions() -> None:
    for name in ("render_rollout", "render_rollout_video", "write_video"):
        assert getattr(sb3_psgail.evaluation, name) is getattr(viz, name)


def test_the_simulator_does_not_import_the_visualisation_package() -> None:
    sim_dir = Path(viz.__file__).resolve().parents[1] / "sim"
    for path in sorted(sim_dir.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            targets = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom):
                targets = [node.module or ""]
            assert not any(t.startswith("sb3_psgail.visualization") for t in targets), f"{path.name} imports {targets}"
    # the alias binds none of the moved names: each is looked up in the visualisation package when asked for
    import sb3_psgail.sim.visualization as old

    assert not set(OLD_SIM) & set(vars(old))
