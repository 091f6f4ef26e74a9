"""``train --data`` with several sources (share, controlled rule, holdout, val_split), ``--min-horizon``,
``--init-from``, ``evaluate --protocol auto``, and the recipe of the long-horizon reproduction."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch as th

from sb3_psgail.cli.config import ConfigError, TrainArgs, build_args
from sb3_psgail.cli.main import build_parser, main
from sb3_psgail.data.sources import (
    DataSource,
    controllable_mask,
    follower_mask,
    format_sources,
    held_out,
    pair_follower_id,
    parse_sources,
    scene_weights,
)
from sb3_psgail.testing.scenes import make_leader_follower_scene, make_straight_road_scene

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / ".." / "shared" / "data"


def _pair(follower: int = 9, leader: int = 7, first_frame: int = 0, name: str | None = None):
    scene = make_leader_follower_scene(num_frames=80)
    stem = name or f"trajectories-i80-pair-{follower}-{leader}"
    return dataclasses.replace(scene, scene_id=stem, source=f"/d/{stem}.txt", first_frame=first_frame)


# ------------------------------------------------------------------------------------------------------------- parsing
def test_sources_parse_in_both_forms_and_write_back_one_canonical_string():
    text = "a:0.5,b:share=0.5:controlled=follower:holdout=last:val_split=0.2"
    sources = parse_sources(text)
    assert sources == [
        DataSource("a", 0.5),
        DataSource("b", 0.5, "follower", "last", 0.2),
    ]
    mapping_form = [{"path": "a", "share": 0.5}, {"path": "b", "share": 0.5, "controlled": "follower", "holdout": "last",
                                                 "val_split": 0.2}]  # fmt: skip
    assert parse_sources(mapping_form) == sources
    assert parse_sources(format_sources(sources)) == sources
    assert parse_sources("b:follower:0.5") == [DataSource("b", 0.5, "follower")]  # bare number and bare rule
    assert parse_sources("synthetic:3:0.2,x:0.8")[0] == DataSource("synthetic:3", 0.2)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("a:0", "share must be a finite number > 0, got '0'"),
        ("a:-0.5", "share must be a finite number > 0"),
        ("a:nan", "share must be a finite number > 0"),
        ("a:0.5:leader", "unknown controlled rule 'leader'; known: all, follower"),
        ("a:holdout=first", "unknown holdout rule 'first'; known: spread, last"),
        ("a:val_split=0.7", r"val_split must be a number in \[0, 0.5\]"),
        ("a:weight=2", "unknown option 'weight'"),
        ("a:0.5,b", "give a share to every source or to none"),
        ("a,,b", "an empty path between commas"),
        ("a:0.5:share=0.4", "share given twice"),
    ],
)
def test_bad_sources_are_refused_naming_the_argument(text, message):
    with pytest.raises(ValueError, match=message) as info:
        parse_sources(text, "--data")
    assert str(info.value).startswith("--data")


def test_bad_sources_on_the_command_line_and_in_a_config_file_are_one_line_errors(tmp_path, capsys):
    assert main(["train", "--data", "a:0.5:leader", "--output", str(tmp_path / "r")]) == 2
    assert "--data 'a:0.5:leader': unknown controlled rule 'leader'" in capsys.readouterr().err
    cfg = tmp_path / "c.yaml"
    cfg.write_text("data:\n  - path: a\n    share: 0\n")
    assert main(["train", "--config", str(cfg), "--output", str(tmp_path / "r")]) == 2
    assert f"'data' in {cfg}" in capsys.readouterr().err
    missing = tmp_path / "nope"
    assert main(["train", "--data", f"{missing}:0.5,{tmp_path}:0.5", "--output", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert f"--data: {missing} does not exist" in err


# --------------------------------------------------------------------------------------------------------------- rules
def test_the_follower_rule_takes_the_first_id_of_the_file_name():
    scene = _pair(follower=9, leader=7)
    assert pair_follower_id(scene) == 9
    assert follower_mask(scene).tolist() == [False, True]
    assert controllable_mask(scene, "all") is None
    swapped = _pair(follower=7, leader=9)
    assert follower_mask(swapped).tolist() == [True, False]
    with pytest.raises(ValueError, match="not named trajectories-i80-pair-<follower>-<leader>"):
        pair_follower_id(_pair(name="some-recording"))
    with pytest.raises(ValueError, match="follower 5 not found once"):
        follower_mask(_pair(follower=5, leader=7))


def test_the_follower_rule_agrees_with_the_geometry_on_every_real_pair():
    """The file-name rule of training and the position rule of car following pick the same vehicle."""
    folder = DATA / "ngsim_i80_pairs"
    if not folder.is_dir():
        pytest.skip(f"{folder} is absent (the project's shared data)")
    from sb3_psgail.data import load_scenes
    from sb3_psgail.evaluation.long_horizon import find_follower

    scenes = list(load_scenes(str(folder), ignore_unknown=True))
    assert len(scenes) == 70
    for scene in scenes:
        assert int(np.flatnonzero(follower_mask(scene))[0]) == find_follower(scene), scene.source


def test_weights_give_each_source_its_share_and_holdout_last_takes_the_latest():
    w = np.array(scene_weights([2, 4], [0.5, 0.5]))
    assert np.allclose(w, [0.25, 0.25, 0.125, 0.125, 0.125, 0.125]) and np.isclose(w.sum(), 1)
    assert np.allclose(scene_weights([1, 1], [1.0, 3.0]), [0.25, 0.75])
    pairs = [_pair(follower=10 + i, first_frame=f) for i, f in enumerate([50, 10, 40, 30, 20])]
    assert held_out(pairs, 0.4, "last") == [0, 2]  # the two latest starts (frames 50 and 40)
    assert held_out(pairs, 0.25, "spread") == [3]


def test_only_the_controllable_vehicles_are_experts():
    from sb3_psgail.experts import extract_demonstrations, keep_controllable

    scenes = [_pair(follower=9, leader=7), make_straight_road_scene(3, 40, rng=np.random.default_rng(0))]
    demos = extract_demonstrations(scenes)
    kept = keep_controllable(demos, scenes, [follower_mask(scenes[0]), None])
    assert {(d.scene_id, d.vehicle_id) for d in kept if d.scene_id == scenes[0].scene_id} == {(scenes[0].scene_id, 9)}
    assert len([d for d in kept if d.scene_id == scenes[1].scene_id]) == len(
        [d for d in demos if d.scene_id == scenes[1].scene_id]
    )


# ------------------------------------------------------------------------------------------------------------ init-from
def _tiny_model(seed: int, **kwargs):
    from sb3_psgail.adversarial import PSGAIL
    from sb3_psgail.envs import DrivingVecEnv
    from sb3_psgail.experts import extract_demonstrations

    scene = make_straight_road_scene(8, 60, rng=np.random.default_rng(0), num_lanes=3)
    env = DrivingVecEnv([scene], n_slots=4, agents_per_scene=2, horizon=20, seed=seed)
    return PSGAIL("MlpGruPolicy", env, extract_demonstrations([scene]), n_steps=8, batch_size=16, seed=seed, **kwargs)


def test_init_from_copies_the_policy_and_discriminator_weights(tmp_path):
    from sb3_psgail.cli.training_data import init_from as init_weights

    source = _tiny_model(seed=1)
    source.save(tmp_path / "source.zip")
    fresh = _tiny_model(seed=2)
    before = [p.clone() for p in fresh.policy.parameters()]
    init_weights(fresh, str(tmp_path / "source.zip"), "cpu")
    for name in ("policy", "discriminator"):
        ours, theirs = getattr(fresh, name).state_dict(), getattr(source, name).state_dict()
        assert ours.keys() == theirs.keys()
        assert all(th.equal(ours[k].cpu(), theirs[k].cpu()) for k in ours), name
    assert any(not th.equal(a, b) for a, b in zip(before, fresh.policy.parameters(), strict=True))
    assert fresh.n_iterations == 0  # the weights only: training starts afresh


def test_init_from_refuses_a_missing_model_and_one_of_other_shapes(tmp_path):
    from sb3_psgail.cli.training_data import init_from as init_weights

    with pytest.raises(ConfigError, match=r"--init-from .*nope\.zip: no such model file"):
        init_weights(_tiny_model(seed=0), str(tmp_path / "nope.zip"), "cpu")
    _tiny_model(seed=0, policy_kwargs={"gru_hidden_size": 16}).save(tmp_path / "small.zip")
    with pytest.raises(ConfigError, match=r"--init-from .*small\.zip: its policy does not fit this model's"):
        init_weights(_tiny_model(seed=0), str(tmp_path / "small.zip"), "cpu")


# -------------------------------------------------------------------------------------------------------------- recipe
def test_the_long_horizon_recipe_carries_the_settings_of_its_reproduction(benchmark_script):
    abl = benchmark_script("long_horizon_ablation")
    # long_horizon_v6_recdisc4: arm v_recdisc4_lambda95 at the ablation's budget (its checkpoint selection is train's
    # keep_best)
    settings = {**abl.BUDGET, **abl.ARMS["v_recdisc4_lambda95"]}
    args = build_args(TrainArgs, build_parser().parse_args(["train", "--recipe", "us101-i80-long"]))
    assert (args.iterations, args.n_slots, args.n_steps) == (settings["iterations"], settings["n_slots"], settings["n_steps"])
    assert (args.horizon, args.min_horizon) == (settings["horizon"], settings["min_horizon"])
    assert (args.gamma, args.gae_lambda) == (settings["gamma"], settings["gae_lambda"])
    assert (args.disc_epochs, args.disc_batch_size) == (settings["disc_epochs"], settings["disc_batch_size"])
    assert settings["recurrent_discriminator"] and args.disc_sequence_length == settings["discriminator_sequence_length"]
    cur = settings["curriculum"]
    stages = len(range(cur["start"], cur["max_agents"] + 1, cur["increment"]))
    assert (args.agents_per_scene, args.curriculum_increment, args.curriculum_max) == (
        cur["start"],
        cur["increment"],
        cur["max_agents"],
    )
    assert args.curriculum_every == settings["iterations"] // stages
    us, i80 = parse_sources(args.data)
    lh = benchmark_script("long_horizon_common")
    assert (us.share, i80.share) == (lh.DEFAULT_SHARES["us101"], lh.DEFAULT_SHARES["i80"])
    assert (us.controlled, i80.controlled, i80.holdout) == ("all", "follower", "last")
    assert Path(us.path).name == lh.US101.name and Path(i80.path).name == lh.I80.name
    assert (args.val_split, i80.val_split) == (0.25, lh.N_VAL_PAIRS / 70)


def test_the_recipe_data_can_be_replaced_and_a_missing_default_path_names_the_recipe(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # ../shared/data does not resolve here
    assert main(["train", "--recipe", "us101-i80-long", "--output", str(tmp_path / "r")]) == 2
    assert "'data' of recipe us101-i80-long (give --data to train on other paths)" in capsys.readouterr().err
    args = build_args(TrainArgs, build_parser().parse_args(["train", "--recipe", "us101-i80-long", "--data", "x:1,y:1"]))
    assert args.data == "x:1,y:1"


# ------------------------------------------------------------------------------------------------------------- evaluate
def test_evaluate_protocol_auto_is_car_following_on_named_pairs_only():
    from sb3_psgail.cli.evaluation_commands import resolve_protocol

    pairs = [_pair(follower=9, leader=7), _pair(follower=7, leader=9)]
    assert resolve_protocol("auto", pairs) == ("car_following", [9, 7])
    assert resolve_protocol("auto", [*pairs, _pair(name="other")]) == ("sampled", None)
    assert resolve_protocol("sampled", pairs) == ("sampled", None)
    assert resolve_protocol("car_following", [_pair(name="other")]) == ("car_following", None)


@pytest.mark.slow
def test_the_long_horizon_recipe_runs_end_to_end_on_both_roads(tmp_path, monkeypatch, capsys):
    """Two short iterations of ``--recipe us101-i80-long`` on the real folders: masks, weights, both verdicts."""
    if not (DATA / "ngsim_i80_pairs").is_dir() or not (DATA / "ngsim_us101_commonroad").is_dir():
        pytest.skip(f"{DATA} lacks the US-101 or I-80 folder (the project's shared data)")
    monkeypatch.chdir(REPO)
    out = tmp_path / "run"
    argv = ["train", "--recipe", "us101-i80-long", "--iterations", "2", "--n-slots", "40", "--n-steps", "10"]
    argv += ["--eval-rollouts", "2", "--disc-epochs", "1", "--no-progress-bar", "--no-tensorboard", "--output", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "56 of ../shared/data/ngsim_i80_pairs (share 0.5, only followers controlled)" in text
    assert "car following, 14 pairs, each follower controlled for 20 s (200 steps)" in text
    assert "5 validation scene(s) of 21 in ../shared/data/ngsim_us101_commonroad" in text
    config = json.loads((out / "config.json").read_text())
    parts = config["validation"]["parts"]
    assert [p["protocol"] for p in parts] == ["sampled", "car_following"]
    assert len(parts[1]["files"]) == 14 and len(config["validation"]["train_scenes"]) == 16 + 56
    assert not set(config["validation"]["scenes"]) & set(config["validation"]["train_scenes"])
    # evaluate without --data: each source's validation files with the verdict's protocol for it
    assert main(["evaluate", "--model", str(out / "model.zip"), "--n-rollouts", "2", "--output", str(tmp_path / "e")]) == 0
    text = capsys.readouterr().out
    assert "car following, 14 pairs, each follower controlled for 20 s (200 steps)" in text
    assert "on 5 validation scene(s) of 21 in ../shared/data/ngsim_us101_commonroad" in text
    assert "2 rollouts of 5 s (50 steps), every vehicle controlled" in text
    for k, protocol in enumerate(("sampled", "car_following")):
        saved = json.loads((tmp_path / "e" / f"source{k}" / "results.json").read_text())
        assert saved["results"][0]["config"]["protocol"] == protocol
    assert f"plot {tmp_path / 'e' / 'source0'} {tmp_path / 'e' / 'source1'}" in text
