"""StepBatch.infos (columns -> SB3's list of dicts) and the env's per-re-pack info columns."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sb3_psgail.envs.infos import StepBatch
from sb3_psgail.envs.vec_env import DrivingVecEnv
from sb3_psgail.testing.scenes import make_straight_road_scene


def _batch(columns: dict[str, np.ndarray], done: np.ndarray) -> StepBatch:
    n, k = len(done), int(done.sum())
    terminal = np.arange(k * 3, dtype=np.float32).reshape(k, 3)
    return StepBatch(np.zeros((n, 3), np.float32), np.zeros(n, np.float32), done, columns, terminal, np.ones(k, bool), 1)


def test_infos_turn_columns_into_python_values_per_slot() -> None:
    columns = {
        "id": np.array([7, 8, 9]),
        "name": np.array(["a", "bb", "c"]),
        "flag": np.array([True, False, True]),
        "pos": np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]),
        "one": np.array([[1.5], [2.5], [3.5]]),
        "none": np.zeros((3, 0)),
    }
    infos = _batch(columns, np.array([False, True, False])).infos()
    assert [list(i)[:6] for i in infos] == [list(columns)] * 3  # the columns' key order
    assert [i["id"] for i in infos] == [7, 8, 9] and all(type(i["id"]) is int for i in infos)
    assert [i["name"] for i in infos] == ["a", "bb", "c"] and all(type(i["name"]) is str for i in infos)
    assert [i["flag"] for i in infos] == [True, False, True] and all(type(i["flag"]) is bool for i in infos)
    assert [i["pos"] for i in infos] == [(1.0, 2.0), (3.0, 4.0), (5.0, 6.0)]
    assert [i["one"] for i in infos] == [(1.5,), (2.5,), (3.5,)]
    assert [i["none"] for i in infos] == [()] * 3
    assert "terminal_observation" not in infos[0] and "terminal_observation" not in infos[2]
    np.testing.assert_array_equal(infos[1]["terminal_observation"], [0.0, 1.0, 2.0])
    assert infos[1]["TimeLimit.truncated"] is True


def test_infos_of_width_zero_columns_alone_and_of_no_columns() -> None:
    assert _batch({"none": np.zeros((2, 0))}, np.zeros(2, bool)).infos() == [{"none": ()}, {"none": ()}]
    assert _batch({}, np.zeros(2, bool)).infos() == [{}, {}]


def test_infos_reject_columns_of_different_lengths() -> None:
    with pytest.raises(ValueError, match="shorter"):
        _batch({"a": np.arange(3), "b": np.arange(2)}, np.zeros(3, bool)).infos()


def test_infos_reject_non_string_keys() -> None:
    with pytest.raises(TypeError, match="info keys must be strings"):
        _batch({1: np.arange(2)}, np.zeros(2, bool)).infos()  # type: ignore[dict-item]


def test_identity_columns_follow_every_repack_and_are_read_only() -> None:
    """Vehicle id, scene id and instance size are kept between re-packs: they must change with the instances."""
    scenes = [
        dataclasses.replace(make_straight_road_scene(12, 80, rng=np.random.default_rng(k), num_lanes=2), scene_id=f"road{k}")
        for k in range(2)
    ]
    env = DrivingVecEnv(scenes, n_slots=6, agents_per_scene=2, horizon=5, prime_steps=2, seed=0)
    env.reset()
    seen: set[tuple[int, ...]] = set()
    seen_scenes: set[tuple[str, ...]] = set()
    for _ in range(4 * 5):  # four episodes: every step's infos checked against the state it came from
        state = env.current_state()
        env.step_async(np.zeros((6, 2), np.float32))
        batch = env.step_batch()
        c = state.controlled
        inst = state.inst[c]
        expected_vid = [scenes[state.specs[k].scene].vehicle_ids[v] for k, v in zip(inst, state.vid[c], strict=True)]
        expected_scene = [scenes[state.specs[k].scene].scene_id for k in inst]
        expected_n = [len(state.specs[k].controlled) for k in inst]
        infos = batch.infos()
        assert [i["vehicle_id"] for i in infos] == expected_vid
        assert [i["scene_id"] for i in infos] == expected_scene
        assert [i["n_controlled"] for i in infos] == expected_n
        seen.add(tuple(expected_vid))
        seen_scenes.add(tuple(expected_scene))
        for key in ("vehicle_id", "scene_id", "n_controlled"):
            with pytest.raises(ValueError, match="read-only"):
                batch.columns[key][0] = batch.columns[key][0]
    assert len(seen) > 1 and len(seen_scenes) > 1  # the re-packs did change the vehicles and the scenes


def test_identity_columns_follow_set_state() -> None:
    scene = make_straight_road_scene(12, 80, rng=np.random.default_rng(0), num_lanes=2)
    env = DrivingVecEnv([scene], n_slots=4, agents_per_scene=2, horizon=5, seed=0)
    env.reset()
    saved = env.get_state()
    first = [i["vehicle_id"] for i in env.step(np.zeros((4, 2), np.float32))[3]]
    for _ in range(10):  # past a re-pack: other vehicles
        env.step(np.zeros((4, 2), np.float32))
    env.set_state(saved)
    assert [i["vehicle_id"] for i in env.step(np.zeros((4, 2), np.float32))[3]] == first


def _frozen(a: np.ndarray) -> np.ndarray:
    a = a.copy()
    a.flags.writeable = False
    return a


def _without_terminal(infos: list[dict[str, object]]) -> list[dict[str, object]]:
    return [{k: v for k, v in i.items() if k != "terminal_observation"} for i in infos]


def test_infos_from_templates_of_frozen_columns_equal_the_plain_dicts() -> None:
    rng = np.random.default_rng(0)
    plain = {
        "id": np.array([7, 8, 9]),
        "name": np.array(["a", "bb", "c"]),
        "step": np.array([1, 2, 3]),
        "pos": rng.random((3, 2)),
        "none": np.zeros((3, 0)),
        "x": rng.random(3),
    }
    frozen = {**plain, "id": _frozen(plain["id"]), "name": _frozen(plain["name"])}
    done = np.array([True, False, False])
    expected = _batch(plain, done).infos()
    for _ in range(2):  # built, then from the cached templates
        got = _batch(frozen, done).infos()
        assert _without_terminal(got) == _without_terminal(expected)
        assert [list(g) for g in got] == [list(e) for e in expected]  # same key order
        assert [[type(v) for v in g.values()] for g in got] == [[type(v) for v in e.values()] for e in expected]
        np.testing.assert_array_equal(got[0]["terminal_observation"], expected[0]["terminal_observation"])
        got[1]["id"] = -1  # a caller's change to its dicts must not reach the next step's
    all_frozen = {k: _frozen(v) for k, v in plain.items() if v.ndim == 1}
    assert _batch(all_frozen, done).infos()[2] == {"id": 9, "name": "c", "step": 3, "x": plain["x"][2]}


def test_infos_templates_follow_new_frozen_arrays() -> None:
    done = np.zeros(2, dtype=bool)
    first = _batch({"id": _frozen(np.array([1, 2])), "v": np.array([0.5, 1.5])}, done).infos()
    second = _batch({"id": _frozen(np.array([3, 4])), "v": np.array([0.5, 1.5])}, done).infos()
    assert [i["id"] for i in first] == [1, 2] and [i["id"] for i in second] == [3, 4]
    view = np.array([5, 6, 7, 8])[::2]
    view.flags.writeable = False  # a read-only view (a transport's buffer) is read afresh, never cached
    assert [i["id"] for i in _batch({"id": view}, done).infos()] == [5, 7]


def test_infos_reject_a_frozen_column_of_another_length() -> None:
    with pytest.raises(ValueError, match="'id' has 2 rows, not one per slot \\(3\\)"):
        _batch({"id": _frozen(np.arange(2)), "v": np.arange(3.0)}, np.zeros(3, bool)).infos()
