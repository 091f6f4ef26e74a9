"""Models saved while the discriminator was called "critic" (the committed ones of ``benchmarks/results``) still load."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch as th

from sb3_psgail.adversarial import GAIL, PSGAIL, RAIL
from sb3_psgail.adversarial.inputs import renamed_model_zip

REPO = Path(__file__).resolve().parents[2]
# the adversarial models (the ego table also commits PPO egos there, which have no discriminator)
COMMITTED = sorted(p for p in REPO.glob("benchmarks/results/*/models/*.zip") if p.name.startswith(("psgail", "gail", "rail")))
#: one model per results folder and method runs by default, the other seeds with the slow tests
FAST = {p for p in COMMITTED if "seed0" in p.name}
CLASSES = {cls.__name__: cls for cls in (PSGAIL, GAIL, RAIL)}


def _saved_class(path: Path) -> str:
    """The class a zip was saved from (the oldest zips do not record it: their name starts with the method)."""
    with zipfile.ZipFile(path) as z:
        saved = json.loads(z.read("data")).get("_saved_class")
    return saved or {"gail": "GAIL", "psgail": "PSGAIL"}[path.name.split("_")[0]]


def test_there_are_committed_models() -> None:
    assert COMMITTED, "no model zips under benchmarks/results/*/models/"


@pytest.mark.parametrize(
    "path",
    [p if p in FAST else pytest.param(p, marks=pytest.mark.slow) for p in COMMITTED],
    ids=lambda p: f"{p.parent.parent.name}/{p.name}",
)
def test_committed_model_loads_with_its_discriminator(path: Path) -> None:
    with zipfile.ZipFile(path) as z:
        old_names = "critic.pth" in z.namelist()
        saved = th.load(io.BytesIO(z.read("critic.pth" if old_names else "discriminator.pth")), map_location="cpu")
    model = CLASSES[_saved_class(path)].load(path, device="cpu")
    for name, tensor in model.discriminator.state_dict().items():
        assert th.equal(tensor, saved[name]), name
    obs = np.zeros((2, *model.observation_space.shape), dtype=np.float32)
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (2, *model.action_space.shape)


def test_a_zip_with_todays_names_is_read_as_it_is(tmp_path: Path) -> None:
    path = tmp_path / "model.zip"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("data", json.dumps({"discriminator_kwargs": {}}))
        z.writestr("discriminator.pth", b"")
    assert renamed_model_zip(str(path)) == str(path)


def test_old_names_are_renamed(tmp_path: Path) -> None:
    path = tmp_path / "old.zip"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("data", json.dumps({"critic_kwargs": {"dropout": 0.1}, "critic_action": "sampled", "n_critic_updates": 3}))
        z.writestr("critic.pth", b"a")
        z.writestr("critic_optimizer.pth", b"b")
    converted = renamed_model_zip(str(path))
    assert not isinstance(converted, str)
    with zipfile.ZipFile(converted) as z:
        assert sorted(z.namelist()) == ["data", "discriminator.pth", "discriminator_optimizer.pth"]
        data = json.loads(z.read("data"))
    # n_critic_updates is the value function's and keeps its name
    assert data == {"discriminator_kwargs": {"dropout": 0.1}, "discriminator_action": "sampled", "n_critic_updates": 3}


def test_the_cli_recognises_an_old_gail_zip() -> None:
    from sb3_psgail.cli.evaluation_commands import load_method

    path = min(p for p in FAST if p.name.startswith("gail"))
    model, _ = load_method(str(path))
    assert type(model) is GAIL
