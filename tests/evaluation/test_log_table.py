"""The fast evaluation paths give the reference paths' results to the bit.

The log table (``use_log_table=True``, the default) against one replay of the log per instance stepped beside the
simulated ones (``use_log_table=False``, the code before), and the recurrent policy's direct ``_predict`` under
``torch.inference_mode`` (``fast_recurrent=True``) against contrib's ``predict``.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest

import sb3_psgail.evaluation.log_table as log_table_module
from sb3_psgail.adversarial import PSGAIL
from sb3_psgail.experts.demonstrations import extract_demonstrations
from sb3_psgail.envs import DrivingVecEnv
from sb3_psgail.evaluation import BASELINES, PolicyDriver, evaluate
from sb3_psgail.evaluation.log_table import LogTable, log_table
from sb3_psgail.sim.simulator import Simulator


@pytest.fixture(scope="module")
def psgail_model(straight_scene) -> PSGAIL:
    """An untrained PS-GAIL model (evaluation costs and paths do not depend on what it learnt)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = DrivingVecEnv([straight_scene], n_slots=6, agents_per_scene=3, horizon=20, seed=0)
        return PSGAIL(
            "MlpGruPolicy", env, extract_demonstrations([straight_scene]), n_steps=20, seed=0, device="cpu", verbose=0
        )


def _drivers(name: str, model: PSGAIL, deterministic: bool) -> tuple[object, object]:
    """(reference driver, fast driver) of one method."""
    if name == "psgail":
        return PolicyDriver(model, deterministic, fast_recurrent=False), PolicyDriver(model, deterministic)
    return BASELINES[name](), BASELINES[name]()


@pytest.mark.parametrize("n_controlled", [3, "all"], ids=["3-controlled", "all-controlled"])
@pytest.mark.parametrize(
    ("name", "deterministic"),
    [
        ("logged_replay", True),
        ("constant_velocity", True),
        ("idm_mobil", True),
        ("random", True),
        ("psgail", True),
        ("psgail", False),
    ],
    ids=["logged-replay", "constant-velocity", "idm-mobil", "random", "psgail-deterministic", "psgail-stochastic"],
)
def test_fast_paths_equal_the_reference(real_scenes, psgail_model, name, deterministic, n_controlled) -> None:
    sim = Simulator(real_scenes)  # a fresh simulator: the table starts empty
    kwargs = dict(
        simulator=sim, n_controlled=n_controlled, n_rollouts=5, n_samples=2, horizon=20, seed=3, deterministic=deterministic
    )
    reference, fast = _drivers(name, psgail_model, deterministic)
    old = evaluate(reference, use_log_table=False, **kwargs)
    new = evaluate(fast, **kwargs)
    pd.testing.assert_frame_equal(new, old, check_exact=True)
    assert new.attrs == old.attrs
    # several batches (a driver reset per instance) and a table already filled by the call above
    few = dict(kwargs, max_instances=3)
    pd.testing.assert_frame_equal(evaluate(fast, **few), evaluate(reference, use_log_table=False, **few), check_exact=True)


def test_each_frame_is_computed_once(real_sim: Simulator, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []
    record = log_table_module.record_vehicles

    def counting(sim, state, obs):  # type: ignore[no-untyped-def]
        calls.append(len(obs.vehicles))
        return record(sim, state, obs)

    monkeypatch.setattr(log_table_module, "record_vehicles", counting)
    sim = Simulator(real_sim.scenes)
    kwargs = dict(simulator=sim, n_controlled=2, n_rollouts=6, horizon=20, seed=1)
    first = evaluate(BASELINES["constant_velocity"](), **kwargs)
    table = log_table(sim)
    assert log_table(sim) is table and len(calls) >= 1
    frames = first.groupby(["scene_index", "start_frame"]).size().index
    needed = {(s, f0 + t) for s, f0 in frames for t in range(1, 21)}
    assert table.frame_done.sum() == len(needed)
    n_calls = len(calls)
    again = evaluate(BASELINES["idm_mobil"](), **kwargs)  # the same instances: nothing left to compute
    assert len(calls) == n_calls
    pd.testing.assert_frame_equal(
        again.filter(like="logged_"), evaluate(BASELINES["idm_mobil"](), use_log_table=False, **kwargs).filter(like="logged_")
    )


def test_gather_errors(straight_sim: Simulator) -> None:
    table = LogTable(straight_sim)
    scene = straight_sim.scenes[0]
    with pytest.raises(ValueError, match="has no logged values"):
        table.gather(np.array([0]), np.array([0]), np.array([2]))
    with pytest.raises(ValueError, match="has no logged values"):
        table.gather(np.array([0]), np.array([0]), np.array([scene.num_frames]))
    with pytest.raises(ValueError, match="max_instances must be >= 1"):
        LogTable(straight_sim, max_instances=0)
    values = table.gather(np.array([0, 0]), np.array([0, 1]), np.array([10, 11]))
    np.testing.assert_array_equal(values["x"], scene.x[[0, 1], [10, 11]])
    np.testing.assert_array_equal(values["speed"], scene.speed[[0, 1], [10, 11]])


def test_gather_rejects_a_vehicle_without_history(make_scene) -> None:
    x = np.stack([np.linspace(0, 200, 40), np.linspace(30, 230, 40)])
    scene = make_scene(x, np.zeros_like(x))
    scene.present[1, :20] = False  # the second vehicle appears at frame 20
    sim = Simulator([scene])
    table = LogTable(sim)
    with pytest.raises(ValueError, match="not present with two logged frames"):
        table.gather(np.array([0]), np.array([1]), np.array([21]))
    assert np.isfinite(table.gather(np.array([0]), np.array([1]), np.array([22]))["x"]).all()
