"""The realism options of the adversarial trainers: bounded actions, the action the discriminator sees, its normalisation,
presets, behaviour cloning, reward augmentation and the per-iteration diagnostics."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch as th
from stable_baselines3.common.logger import configure

from sb3_psgail.adversarial import GAIL, PRESETS, PSGAIL, RAIL, behavior_clone
from pathlib import Path

from sb3_psgail.experts.demonstrations import extract_demonstrations
from sb3_psgail.envs import DrivingVecEnv

REAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim_us101_commonroad" / "USA_US101-10_1_T-1.xml"
TINY = {"n_steps": 20, "batch_size": 100, "discriminator_trainer_kwargs": {"n_epochs": 2, "batch_size": 200}, "seed": 0}


def make_env(scene, agents=5, seed=0):
    return DrivingVecEnv([scene], n_slots=10, agents_per_scene=agents, horizon=30, seed=seed)


def record_scored(model):
    """Make the reward wrapper keep every pair it scores."""
    model.reward_wrapper.record_samples = True
    return model


def test_defaults_are_the_ablations_choice(scene, demos):
    model = PSGAIL("MlpGruPolicy", make_env(scene), demos, **TINY)
    assert model.policy.squash_actions and model.discriminator_action == "applied"
    assert model.discriminator_normalize_actions and model.discriminator_obs_normalization == "policy"
    original = PSGAIL("MlpGruPolicy", make_env(scene), demos, discriminator_action="sampled", **TINY)
    assert not original.policy.squash_actions  # the raw sample is scored: a clipped Gaussian, as the original
    legacy = PSGAIL("MlpGruPolicy", make_env(scene), demos, preset="legacy", **TINY)
    assert not legacy.policy.squash_actions and legacy.discriminator_obs_normalization == "expert"
    assert not legacy.discriminator_normalize_actions


def test_clipped_policy_critic_sees_the_clipped_action_and_trains_on_it(scene, demos):
    model = record_scored(PSGAIL("MlpGruPolicy", make_env(scene), demos, preset="legacy", **TINY))
    model.learn(200)
    raw = model.rollout_buffer.actions.reshape(-1, 2)
    assert (np.abs(raw) > 1).any(), "std 1 at init: some samples fall beyond the bounds"
    _, scored = model.reward_wrapper.pop_samples()
    np.testing.assert_array_equal(scored, np.clip(raw, -1, 1))
    _, trained = model.discriminator_trainer.replay.arrays()
    np.testing.assert_array_equal(trained, np.clip(raw, -1, 1))


def test_sampled_critic_action_scores_and_trains_on_the_raw_sample(scene, demos):
    # raw discriminator actions: z-scored ones are clipped at 10 expert std, 0.05 on this straight road's tiny accelerations
    model = record_scored(
        PSGAIL(
            "MlpGruPolicy",
            make_env(scene),
            demos,
            discriminator_action="sampled",
            discriminator_normalize_actions=False,
            **TINY,
        )
    )
    model.learn(200)
    raw = model.rollout_buffer.actions.reshape(-1, 2)
    _, scored = model.reward_wrapper.pop_samples()
    np.testing.assert_array_equal(scored, raw)
    _, trained = model.discriminator_trainer.replay.arrays()
    np.testing.assert_array_equal(trained, raw)
    # the score depends on the action beyond the bound (no dead zone)
    obs = np.repeat(demos[0].observations[:1], 3, axis=0)
    scores = model.discriminator.predict_scores(obs, np.array([[1.0, 0.0], [1.5, 0.0], [2.0, 0.0]], np.float32))
    assert len(np.unique(scores)) == 3


def test_squashed_policy_drives_tanh_of_its_gaussian_sample(scene, demos):
    model = record_scored(PSGAIL("MlpGruPolicy", make_env(scene), demos, policy_kwargs={"squash_actions": True}, **TINY))
    model.learn(200)
    raw = model.rollout_buffer.actions.reshape(-1, 2)
    _, scored = model.reward_wrapper.pop_samples()
    np.testing.assert_allclose(scored, np.tanh(raw), rtol=1e-6)
    obs = demos[0].observations[:5]
    det, _ = model.predict(obs, deterministic=True)
    with th.no_grad():
        dist = model.policy.get_distribution(th.as_tensor(obs), (th.zeros(1, 5, 64), th.zeros(1, 5, 64)), th.ones(5))[0]
    np.testing.assert_allclose(det, np.tanh(dist.distribution.mean.numpy()), rtol=1e-5)
    assert (np.abs(det) < 1).all()


def test_squash_needs_unit_bounds_and_excludes_sampled_critic_action(scene, demos):
    with pytest.raises(ValueError, match="discriminator_action='sampled' with squash_actions"):
        PSGAIL("MlpGruPolicy", make_env(scene), demos, discriminator_action="sampled", policy_kwargs={"squash_actions": True})
    with pytest.raises(ValueError, match="discriminator_action must be"):
        PSGAIL("MlpGruPolicy", make_env(scene), demos, discriminator_action="clipped")


def test_policy_self_normalisation_maps_policy_obs_to_their_own_z_scores(scene, demos):
    model = PSGAIL(
        "MlpGruPolicy",
        make_env(scene),
        demos,
        discriminator_obs_normalization="policy",
        discriminator_normalize_actions=False,
        **TINY,
    )
    assert model._policy_obs_stats is None
    model.learn(200)
    obs = model.rollout_buffer.observations.reshape(-1, model.discriminator.observation_dim)
    mean, std = model._policy_obs_stats
    np.testing.assert_allclose(mean, obs.mean(axis=0), rtol=1e-5, atol=1e-5)
    mapped = model._policy_obs_for_discriminator(obs)
    z = model.discriminator.normalize_inputs(th.as_tensor(np.concatenate([mapped, np.zeros((len(obs), 2), np.float32)], 1)))
    expected = np.clip((obs - mean) / std, -10, 10)
    np.testing.assert_allclose(z[:, : obs.shape[1]].numpy(), expected, atol=2e-3)


def test_critic_action_z_scoring_uses_expert_statistics(scene, demos):
    model = PSGAIL("MlpGruPolicy", make_env(scene), demos, discriminator_normalize_actions=True, **TINY)
    acts = np.concatenate([d.actions for d in demos])
    std = acts.std(axis=0)
    expected = np.where(std < 1e-6, 1.0, std)  # the straight road has no turning: a constant input is only centred
    np.testing.assert_allclose(model.discriminator.input_std[-2:].numpy(), expected, rtol=1e-4)
    legacy = PSGAIL("MlpGruPolicy", make_env(scene), demos, discriminator_normalize_actions=False, **TINY)
    np.testing.assert_array_equal(legacy.discriminator.input_std[-2:].numpy(), [1.0, 1.0])


def test_original_preset_and_explicit_arguments_win(scene, demos):
    model = PSGAIL("MlpGruPolicy", make_env(scene), demos, preset="original", seed=0)
    assert isinstance(model.discriminator_optimizer, th.optim.RMSprop)
    assert (model.target_kl, model.cg_damping, model.line_search_max_iter) == (0.01, 1e-5, 50)
    assert model.discriminator_action == "sampled" and model.discriminator_obs_normalization == "policy"
    wrapper = model.reward_wrapper
    assert (wrapper.center_reward, wrapper.score_clip, wrapper.stats_momentum, wrapper.clip_actions) == (
        False,
        100.0,
        0.01,
        False,
    )
    assert model.discriminator_trainer.n_epochs == 40 and model.discriminator_trainer.batch_size == 2000
    custom = PSGAIL(
        "MlpGruPolicy", make_env(scene), demos, preset="original", target_kl=0.05, discriminator_trainer_kwargs={"n_epochs": 3}
    )
    assert custom.target_kl == 0.05
    assert (
        custom.discriminator_trainer.n_epochs == 3 and custom.discriminator_trainer.batch_size == 2000
    )  # merged, not replaced
    with pytest.raises(ValueError, match="unknown preset 'paper'"):
        PSGAIL("MlpGruPolicy", make_env(scene), demos, preset="paper")
    assert "original" in PRESETS


def _mean_action_mse(model, demos) -> float:
    errors = []
    for d in demos:
        state = None
        start = np.ones(1, dtype=bool)
        preds = []
        for t in range(len(d)):
            a, state = model.predict(d.observations[t : t + 1], state=state, episode_start=start, deterministic=True)
            start = np.zeros(1, dtype=bool)
            preds.append(a[0])
        errors.append(np.square(np.array(preds) - d.actions).sum(axis=1))
    return float(np.mean(np.concatenate(errors)))


@pytest.mark.skipif(not REAL.exists(), reason=f"real CommonRoad data not found at {REAL}")
@pytest.mark.parametrize("squash", [False, True])
def test_behaviour_cloning_fits_the_expert_actions(squash):
    import warnings

    from sb3_psgail.data import load_scenes

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        real = load_scenes(REAL)
        env = DrivingVecEnv(real, n_slots=10, agents_per_scene=1, horizon=30, seed=0)
        subset = extract_demonstrations(real, simulator=env.sim)[:8]
    model = PSGAIL("MlpGruPolicy", env, subset, policy_kwargs={"squash_actions": squash}, **TINY)
    before = _mean_action_mse(model, subset)
    result = model.pretrain_bc(n_epochs=40, seq_len=30, batch_size=8)
    after = _mean_action_mse(model, subset)
    assert result.n_pairs == sum(len(d) for d in subset)  # every pair is used, the tails padded and masked
    assert result.nll[-1] < result.nll[0]
    assert after < 0.5 * before, (before, after)
    assert result.action_mse == pytest.approx(after, rel=0.05)  # the windows' zero start matches predict's


def test_bc_warm_start_runs_once_before_the_first_iteration(scene, demos, tmp_path):
    model = PSGAIL("MlpGruPolicy", make_env(scene), demos, bc_epochs=1, **TINY)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(200)
    assert model._bc_done
    log = pd.read_csv(tmp_path / "progress.csv")
    assert "bc/nll" in log.columns
    with pytest.raises(ValueError, match="has no time order"):
        obs = np.concatenate([d.observations for d in demos])
        acts = np.concatenate([d.actions for d in demos])
        PSGAIL("MlpGruPolicy", make_env(scene), (obs, acts), **TINY).pretrain_bc(1)
    with pytest.raises(ValueError, match="seq_len must be >= 1"):
        behavior_clone(model.policy, [(demos[0].observations, demos[0].actions)], seq_len=0)


def test_rail_adds_the_env_penalties(scene, demos):
    model = RAIL("MlpGruPolicy", make_env(scene), demos, penalty_weight=2.0, **TINY)
    assert model.reward_wrapper.env_reward_weight == 2.0
    with pytest.raises(ValueError, match="contradicts penalty_weight"):
        RAIL("MlpGruPolicy", make_env(scene), demos, penalty_weight=2.0, reward_kwargs={"env_reward_weight": 1.0})


def test_diagnostics_are_logged_every_iteration(scene, demos, tmp_path):
    model = PSGAIL("MlpGruPolicy", make_env(scene), demos, preset="legacy", **TINY)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(400)
    log = pd.read_csv(tmp_path / "progress.csv")
    for key in (
        "diag/accel_at_bound",
        "diag/raw_accel_beyond_bound",
        "diag/hard_accel_frac",
        "diag/mean_abs_accel",
        "diag/expert_mean_abs_accel",
        "diag/disc_accel_sensitivity",
        "diag/action_std_accel",
    ):
        # SB3 dumps the logs before train() of each iteration: 2 iterations leave 1 dumped row of train-time values
        assert log[key].notna().sum() == 1, key
    # std 1 at init: about 32 % of raw samples beyond ±1, all of them executed at the bound
    row = log.dropna(subset=["diag/accel_at_bound"]).iloc[0]
    assert 0.15 < row["diag/raw_accel_beyond_bound"] < 0.5
    assert row["diag/accel_at_bound"] == pytest.approx(row["diag/raw_accel_beyond_bound"], abs=0.01)
    assert row["diag/action_std_accel"] == pytest.approx(1.0, abs=0.05)


def test_new_settings_survive_save_and_load(scene, demos, tmp_path):
    model = PSGAIL(
        "MlpGruPolicy",
        make_env(scene),
        demos,
        discriminator_obs_normalization="policy",
        discriminator_normalize_actions=True,
        policy_kwargs={"squash_actions": True},
        **TINY,
    )
    model.learn(200)
    model.save(tmp_path / "m.zip")
    loaded = PSGAIL.load(tmp_path / "m.zip", env=make_env(scene), demonstrations=demos)
    assert loaded.policy.squash_actions and loaded.discriminator_obs_normalization == "policy"
    np.testing.assert_array_equal(loaded._policy_obs_stats[0], model._policy_obs_stats[0])
    np.testing.assert_array_equal(loaded.discriminator.input_std.numpy(), model.discriminator.input_std.numpy())
    obs = demos[0].observations[:4]
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


def test_the_policy_already_observes_its_previous_action(scene):
    """Why there is no separate previous-action input (the original's ``state_include_action``): the ``accel`` and
    ``turn_rate_global`` features of a controlled vehicle are exactly the action it applied at the previous step."""
    from sb3_psgail import FEATURE_NAMES

    env = make_env(scene)
    env.reset()
    rng = np.random.default_rng(0)
    ia, it = FEATURE_NAMES.index("accel"), FEATURE_NAMES.index("turn_rate_global")
    low, high = env.sim.dynamics_config.accel_bounds[1], env.sim.dynamics_config.turn_rate_bounds[1]
    for _ in range(10):
        act = rng.uniform(-1, 1, (env.num_envs, 2)).astype(np.float32)
        obs, _, dones, _ = env.step(act)
        np.testing.assert_allclose(obs[~dones, ia], act[~dones, 0] * low, atol=1e-5)
        np.testing.assert_allclose(obs[~dones, it], act[~dones, 1] * high, atol=1e-6)


def test_default_discriminator_epochs_are_recorded_and_old_zips_keep_theirs(scene, demos, tmp_path):
    import json
    import zipfile

    from sb3_psgail.adversarial.discriminator.trainer import DEFAULT_N_EPOCHS, LEGACY_DEFAULT_N_EPOCHS

    model = PSGAIL("MlpGruPolicy", make_env(scene), demos, n_steps=20, batch_size=100, seed=0)
    assert model.discriminator_trainer.n_epochs == DEFAULT_N_EPOCHS == 10
    assert model.discriminator_trainer_kwargs["n_epochs"] == DEFAULT_N_EPOCHS  # saved with the model
    model.save(tmp_path / "new.zip")
    loaded = PSGAIL.load(tmp_path / "new.zip", device="cpu", demonstrations=demos)
    assert loaded.discriminator_trainer.n_epochs == DEFAULT_N_EPOCHS
    # a zip written before the epochs were recorded trained with the default of its day
    with zipfile.ZipFile(tmp_path / "new.zip") as src, zipfile.ZipFile(tmp_path / "old.zip", "w") as dst:
        for item in src.infolist():
            payload = src.read(item.filename)
            if item.filename == "data":
                data = json.loads(payload)
                data["discriminator_trainer_kwargs"].pop("n_epochs")
                payload = json.dumps(data).encode()
            dst.writestr(item, payload)
    old = PSGAIL.load(tmp_path / "old.zip", device="cpu", demonstrations=demos)
    assert old.discriminator_trainer.n_epochs == LEGACY_DEFAULT_N_EPOCHS == 40


def test_the_value_fit_minibatch_defaults_to_the_ablation_choice_and_saved_models_keep_theirs(scene, demos, tmp_path):
    import warnings

    from sb3_psgail.adversarial.trainer import DEFAULT_VALUE_BATCH_SIZE
    from sb3_psgail.trpo_recurrent import RecurrentTRPO

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # 1 000 does not divide this tiny rollout: RecurrentTRPO says so
        model = PSGAIL("MlpGruPolicy", make_env(scene), demos, n_steps=20, seed=0)
        assert model.batch_size == DEFAULT_VALUE_BATCH_SIZE == 1000
        assert GAIL("MlpGruPolicy", make_env(scene, agents=1), demos, n_steps=20, seed=0).batch_size == 1000
        # the generic algorithm keeps contrib's default
        assert RecurrentTRPO("MlpGruPolicy", make_env(scene), n_steps=20, seed=0).batch_size == 128
    explicit = PSGAIL("MlpGruPolicy", make_env(scene), demos, **TINY)
    assert explicit.batch_size == 100
    explicit.save(tmp_path / "b100.zip")
    assert PSGAIL.load(tmp_path / "b100.zip", device="cpu", demonstrations=demos).batch_size == 100
