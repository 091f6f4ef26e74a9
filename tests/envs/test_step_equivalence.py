"""DrivingVecEnv.step gives the same observations, rewards, dones and info dicts as the plain code it replaced.

The reference is the env with the plain forms put back: ``np.clip`` for the action clipping and a writable slot map
(so that ``scene_index`` is set in every info dict instead of sitting in the per-slot templates).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from sb3_psgail.envs.vec_env import DrivingVecEnv
from sb3_psgail.sim import dynamics
from sb3_psgail.testing.scenes import make_straight_road_scene


def _plain_clip_action(accel: np.ndarray, turn_rate: np.ndarray, config: dynamics.DynamicsConfig) -> Any:
    return np.clip(accel, *config.accel_bounds), np.clip(turn_rate, *config.turn_rate_bounds)


def _plain_denormalize_action(action: np.ndarray, config: dynamics.DynamicsConfig) -> Any:
    action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    (alo, ahi), (wlo, whi) = config.accel_bounds, config.turn_rate_bounds
    return alo + (action[..., 0] + 1) * (ahi - alo) / 2, wlo + (action[..., 1] + 1) * (whi - wlo) / 2


def _plain_update_slots(self: DrivingVecEnv) -> None:
    assert self._state is not None
    self._slot_instance = self._state.inst[self._state.controlled]


def _run(scenes: list[Any], actions: np.ndarray) -> list[tuple[Any, ...]]:
    env = DrivingVecEnv(scenes, n_slots=actions.shape[1], agents_per_scene=2, horizon=7, prime_steps=2, seed=3)
    out: list[tuple[Any, ...]] = [(env.reset().copy(),)]
    for a in actions:
        obs, rewards, dones, infos = env.step(a)
        out.append((obs.copy(), rewards.copy(), dones.copy(), infos))
    return out


def _scenes() -> list[Any]:
    return [
        dataclasses.replace(make_straight_road_scene(14, 90, rng=np.random.default_rng(k), num_lanes=2), scene_id=f"r{k}")
        for k in range(3)
    ]


def test_steps_equal_the_plain_code_over_repacks(monkeypatch: pytest.MonkeyPatch) -> None:
    scenes = _scenes()
    # beyond [-1, 1] on purpose: the clipping is part of what is compared
    actions = np.random.default_rng(0).uniform(-1.6, 1.6, (70, 6, 2)).astype(np.float32)
    new = _run(scenes, actions)
    monkeypatch.setattr(dynamics, "clip_action", _plain_clip_action)
    monkeypatch.setattr(dynamics, "denormalize_action", _plain_denormalize_action)
    monkeypatch.setattr(DrivingVecEnv, "_update_slots", _plain_update_slots)
    old = _run(scenes, actions)
    assert sum(bool(step[2].all()) for step in new[1:]) == 10  # ten re-packs of all instances
    np.testing.assert_array_equal(new[0][0], old[0][0])
    for (o1, r1, d1, i1), (o2, r2, d2, i2) in zip(new[1:], old[1:], strict=True):
        for a, b in ((o1, o2), (r1, r2), (d1, d2)):
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
        assert [list(i) for i in i1] == [list(i) for i in i2]  # same keys in the same order
        for x, y in zip(i1, i2, strict=True):
            for key in x:
                if key == "terminal_observation":
                    assert x[key].dtype == y[key].dtype and x[key].tobytes() == y[key].tobytes()
                else:
                    assert type(x[key]) is type(y[key]) and x[key] == y[key], key


def test_clip_action_equals_np_clip_with_nan_inf_and_signed_zeros() -> None:
    cfg = dynamics.DynamicsConfig()
    values = np.random.default_rng(1).normal(0, 5, 4000)
    values[::7], values[::11], values[::13], values[::17] = np.nan, np.inf, -np.inf, -0.0
    for a, w in ((values, values[::-1]), (values.astype(np.float32), values[::-1].astype(np.float32)), (2.5, -9)):
        got, want = dynamics.clip_action(a, w, cfg), _plain_clip_action(a, w, cfg)  # type: ignore[arg-type]
        for g, e in zip(got, want, strict=True):
            assert type(g) is type(e) and np.asarray(g).dtype == np.asarray(e).dtype
            assert np.asarray(g).tobytes() == np.asarray(e).tobytes()
    action = np.stack([values, values[::-1]], axis=1)
    for g, e in zip(dynamics.denormalize_action(action, cfg), _plain_denormalize_action(action, cfg), strict=True):
        assert g.tobytes() == e.tobytes()
