"""The one IDM / MOBIL implementation (sb3_psgail.agents.idm) and the bit-identity of its two users.

The digests below were computed with the code before IDM was written once (commit 3f30d9a, where the synthetic
generator and the IDM baseline each had their own copy), on the development machine (x86-64, numpy 2.4.6), by the
same ``_digests`` function run on that checkout. They pin the synthetic traffic (two seeds, through the NGSIM loader)
and the IDM baseline's ``evaluate()`` rows and RMSE on a real US-101 scene bit for bit. The loader's trigonometry and
the baseline's ``np.power`` come from numpy's SIMD kernels, so another CPU or numpy version may round differently:
the test then skips instead of failing, and says why.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from sb3_psgail.agents.idm import idm_acceleration, mobil_incentive, mobil_is_safe

REAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim_us101_commonroad" / "USA_US101-4_1_T-1.xml"
#: recorded with the old code, see the module docstring
OLD_DIGESTS = {
    "frame_seed0": "e12bd9cfd901bc10",
    "scenes_seed0": "6108f1a9474765e7",
    "n_scenes_seed0": 2,
    "frame_seed7": "a633681bb055fff6",
    "scenes_seed7": "baeca6a60065f27e",
    "n_scenes_seed7": 2,
    "idm_mobilTrue_rollout": "1e18601e45193906",
    "idm_mobilTrue_rmse": {
        "rmse_position": "0x1.68a202b0b9d61p+1",
        "rmse_lane_offset": "0x1.d4037f13ce01bp-2",
        "rmse_speed": "0x1.4fd1889da6fb9p+0",
    },
    "idm_mobilFalse_rollout": "7ec0cfd928cb7223",
    "idm_mobilFalse_rmse": {
        "rmse_position": "0x1.63004d56c696ep+1",
        "rmse_lane_offset": "0x1.568189afc8f3ap-2",
        "rmse_speed": "0x1.48c51c88b990bp+0",
    },
}
RECORDED_ON = {"numpy": "2.4.6", "machine": "x86_64"}
#: numeric columns ``evaluate()`` gained after the digests were recorded (the gap step metric, commit 91d972e): left
#: out of the rollout digest, which covers exactly the columns it covered then
ADDED_COLUMNS = ("gap_to_leader", "logged_gap_to_leader")


def _hash(*arrays: np.ndarray) -> str:
    m = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        m.update(str(a.dtype).encode())
        m.update(str(a.shape).encode())
        m.update(a.tobytes())
    return m.hexdigest()[:16]


def _digests() -> dict:
    from sb3_psgail.data import synthetic_scenes
    from sb3_psgail.data.commonroad import load_commonroad
    from sb3_psgail.data.synthetic import SyntheticConfig, simulate_traffic
    from sb3_psgail.evaluation import IDMDriver, evaluate
    from sb3_psgail.evaluation.metrics import mean_rmse

    out: dict = {}
    for seed in (0, 7):
        cfg = SyntheticConfig.small(seed=seed, on_ramp=True, ramp_end=200.0)
        df = simulate_traffic(cfg)
        out[f"frame_seed{seed}"] = _hash(*[df[c].to_numpy() for c in df.columns])
        scenes = synthetic_scenes(cfg, loader_kwargs={"max_frames_per_scene": 100})
        arrays = [a for s in scenes for a in (s.x, s.y, s.heading, s.speed, s.present, s.vehicle_ids, s.length, s.width)]
        out[f"scenes_seed{seed}"] = _hash(*arrays)
        out[f"n_scenes_seed{seed}"] = len(scenes)
    scene = load_commonroad(REAL)
    for mobil in (True, False):
        df = evaluate(IDMDriver(mobil=mobil), [scene], n_controlled="all", n_rollouts=3, horizon=60, seed=0)
        num = df.select_dtypes("number").drop(columns=list(ADDED_COLUMNS))
        out[f"idm_mobil{mobil}_rollout"] = _hash(*[num[c].to_numpy() for c in num.columns])
        out[f"idm_mobil{mobil}_rmse"] = {k: float(v).hex() for k, v in mean_rmse(df).items()}
    return out


def test_synthetic_traffic_and_idm_baseline_are_bit_identical_to_before():
    import platform

    if not REAL.is_file():
        pytest.skip(f"shared data not present under {REAL}")
    here = {"numpy": np.__version__, "machine": platform.machine()}
    new = _digests()
    if new != OLD_DIGESTS and here != RECORDED_ON:
        pytest.skip(f"digests were recorded on {RECORDED_ON}, this is {here}: rounding may differ")
    assert new == OLD_DIGESTS


# ----------------------------------------------------------------------------------------------------------------
# the maths
P = dict(max_accel=1.5, comfortable_decel=2.0, time_headway=1.2, min_gap=2.0)


def test_free_road_and_equilibrium():
    v = np.array([0.0, 10.0, 30.0])
    free = idm_acceleration(v, 30.0, np.full(3, np.inf), np.zeros(3), **P)
    np.testing.assert_allclose(free, 1.5 * (1 - (v / 30.0) ** 4), rtol=1e-15)
    assert free[2] == 0.0  # at the desired speed on a free road
    # at the equilibrium gap s = (s0 + vT) / sqrt(1 - (v/v0)^4), following a leader at the same speed, a = 0
    s_eq = (2.0 + 20.0 * 1.2) / np.sqrt(1 - (20.0 / 30.0) ** 4)
    assert idm_acceleration(np.array([20.0]), 30.0, np.array([s_eq]), np.zeros(1), **P)[0] == pytest.approx(0.0, abs=1e-12)
    # approaching brakes harder than following at the same gap; beyond the equilibrium gap it accelerates
    close = idm_acceleration(np.array([20.0, 20.0, 20.0]), 30.0, np.array([20.0, 20.0, 40.0]), np.array([0.0, 5.0, 0.0]), **P)
    assert close[1] < close[0] < 0 < close[2]  # 20 m is inside the equilibrium gap (30 m), 40 m beyond it


def test_delta_none_is_four_by_products_and_the_gap_floor():
    rng = np.random.default_rng(0)
    v, gap, dv = rng.uniform(0, 35, 1000), rng.uniform(0.5, 80, 1000), rng.normal(0, 3, 1000)
    by_products = idm_acceleration(v, 30.0, gap, dv, **P)
    by_pow = idm_acceleration(v, 30.0, gap, dv, **P, delta=4.0)
    np.testing.assert_allclose(by_products, by_pow, rtol=0, atol=1e-12)
    r = v / 30.0
    s_star = 2.0 + np.maximum(v * 1.2 + v * dv / (2 * np.sqrt(3.0)), 0)
    np.testing.assert_array_equal(by_products, 1.5 * ((1.0 - (r * r) * (r * r)) - (s_star / gap) ** 2))
    # a gap at or below zero is taken as the floor (no division by zero), which a non-finite gap is not
    at_floor = idm_acceleration(np.array([5.0, 5.0]), 30.0, np.array([-1.0, 0.1]), np.zeros(2), **P, gap_floor=0.1)
    assert at_floor[0] == at_floor[1] and np.isfinite(at_floor).all()
    # negative speeds (a reversing state) count as 0 in the free-road term only
    assert idm_acceleration(np.array([-1.0]), 30.0, np.array([np.inf]), np.zeros(1), **P)[0] == 1.5


def test_mobil():
    gain = mobil_incentive(np.array([1.0]), np.array([0.2]), np.array([-0.5]), np.array([0.3]), 0.5)
    assert gain[0] == pytest.approx(1.0 - 0.2 + 0.5 * (-0.5 + 0.3))
    assert mobil_is_safe(np.array([-3.9, -4.0, -4.1]), 4.0).tolist() == [True, True, False]


def test_gap_floor_must_be_positive():
    with pytest.raises(ValueError, match=r"gap_floor must be > 0 m, got 0\.0"):
        idm_acceleration(np.array([5.0]), 30.0, np.array([10.0]), np.zeros(1), **P, gap_floor=0.0)
