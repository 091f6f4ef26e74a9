"""The state view (``env.render()``): its colours, its errors, and that it draws what the rollout view draws."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_psgail.evaluation import ConstantVelocityDriver, evaluate
from sb3_psgail.sim.simulator import InstanceSpec, Simulator
from sb3_psgail.visualization import COLLIDING, CONTROLLED, LOGGED, render_rollout, render_state

SIZE = dict(width=400, height=160, view_length=60.0)


def count(frame: np.ndarray, colour: tuple[int, int, int]) -> int:
    return int((frame == np.array(colour, dtype=np.uint8)).all(axis=-1).sum())


def _run(make_scene, two_cars, collide: bool, steps: int):
    scene = make_scene(*two_cars(collide, offset=1.0))  # the other car hits the controlled one half a width aside
    sim = Simulator([scene])
    spec = InstanceSpec(scene=0, start=5, controlled=np.array([0]), horizon=10)
    state, result = sim.reset([spec])
    for _ in range(steps):  # constant velocity: no acceleration, no turn
        state, result = sim.step(state, np.zeros(1), np.zeros(1))
    return scene, spec, sim, state, result


@pytest.mark.parametrize("step", [0, 10], ids=["start", "collision"])
def test_env_render_and_the_video_draw_the_same_frame(make_scene, two_cars, step: int) -> None:
    scene, spec, sim, state, result = _run(make_scene, two_cars, collide=True, steps=step)
    assert bool(result.is_colliding[0]) == (step == 10)
    env_frame = render_state(sim, state, 0, **SIZE)
    df = evaluate(ConstantVelocityDriver(), [scene], instances=[spec], horizon=10)
    video = render_rollout(df, [scene], **SIZE)
    np.testing.assert_array_equal(env_frame, video[step])


def test_a_replayed_vehicle_hit_by_a_colliding_one_is_red(make_scene, two_cars) -> None:
    """Fixed with the move to sb3_psgail.visualization: env.render() drew it grey, the videos red."""
    *_, sim, state, _ = _run(make_scene, two_cars, collide=False, steps=10)
    calm = render_state(sim, state, 0, legend=False, **SIZE)
    *_, sim, state, result = _run(make_scene, two_cars, collide=True, steps=10)
    assert result.is_colliding.all()
    crash = render_state(sim, state, 0, legend=False, **SIZE)
    one_car = count(calm, CONTROLLED)
    assert one_car > 100 and count(calm, LOGGED) == pytest.approx(one_car, rel=0.1) and count(calm, COLLIDING) == 0
    # both cars red, half a width apart: more red than one car, and nothing left grey or blue
    assert count(crash, COLLIDING) > 1.3 * one_car and count(crash, LOGGED) == 0 and count(crash, CONTROLLED) == 0


def test_bad_arguments_are_named(make_scene, two_cars) -> None:
    *_, sim, state, _ = _run(make_scene, two_cars, collide=False, steps=0)
    with pytest.raises(ValueError, match=r"instance must be in 0\.\.0, got 1"):
        render_state(sim, state, 1)
    with pytest.raises(ValueError, match="width and height"):
        render_state(sim, state, 0, width=0)
    with pytest.raises(ValueError, match="view_length must be > 0"):
        render_state(sim, state, 0, view_length=-5.0)
