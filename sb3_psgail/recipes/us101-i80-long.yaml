# One driver for both roads: the settings of the long-horizon reproduction (benchmarks/results/long_horizon_v1/, arm
# b_20s of benchmarks/realism/long_horizon_ablation.py at 100 iterations), as options of `sb3-psgail train`. Bump
# `version` whenever `train` changes. A warm start from a saved model is one more option: `init_from: <model zip or
# pretrained name>` (the policy and discriminator weights, before training).
name: us101-i80-long
version: 2
description: >
  PS-GAIL on both roads in one env: the US-101 CommonRoad scenes (every 4th held out) and the I-80 leader-follower
  pairs (the latest fifth by start time held out; only each pair's follower is controlled and is an expert), half of
  the controlled vehicles on each road, episodes of up to 20 s following the data (at least 4 s), gamma 0.99,
  curriculum 10 -> 30 agents per scene. Judged by car following at 20 s on the held-out pairs and at 5 s with every
  vehicle controlled on the held-out US-101 scenes.
data: >
  both folders, with their options: ../shared/data/ngsim_us101_commonroad:0.5 and
  ../shared/data/ngsim_i80_pairs:0.5:controlled=follower:holdout=last:val_split=0.2 (the `data` option below, relative to the
  repository root as in this project's CI); give --data with the same options to use copies elsewhere
expected:
  wall_time: >
    PS-GAIL seeds 0-2: 1 105 / 860 / 521 s of training (100 iterations) plus 4-18 s of set-up and 6-12 s of
    evaluation, i.e. about 9-19 min per model on 2 cores with a second training on the other core and a load average
    of 10-15; measured through benchmarks/realism/long_horizon_reproduce.py (its runs/*.json, train_s), not yet
    through `train --recipe`
  validation: >
    measured by the reproduction on its split (the same one as here: US-101 sorted file names every 4th, the last 14
    I-80 pairs by start time): I-80 car following, 14 pairs, position RMSE at 20 s 15.1 +- 15.9 m over seeds 0-2
    (33.3 / 7.0 / 4.9 m) against 48.7 m for constant velocity and 49.2 m for IDM, speed RMSE 1.04 m/s, no collision
    or off-road step; US-101 at 5 s, every vehicle controlled, 100 windows: 7.46 +- 0.12 m against 6.15 m for
    constant velocity (missed by 1.3 m) and 8.49 m for IDM + MOBIL
  source: benchmarks/results/long_horizon_v1/README.md
train:
  algo: psgail
  data:
    - path: ../shared/data/ngsim_us101_commonroad
      share: 0.5
    - path: ../shared/data/ngsim_i80_pairs
      share: 0.5
      controlled: follower
      holdout: last
      val_split: 0.2
  val_split: 0.25
  ignore_unknown: true
  iterations: 100
  n_slots: 200
  n_steps: 40
  horizon: 200
  min_horizon: 40
  agents_per_scene: 10
  curriculum_increment: 10
  curriculum_every: 33
  curriculum_max: 30
  gamma: 0.99
  gae_lambda: 1.0
  target_kl: 0.01
  disc_epochs: 10
  disc_batch_size: 1000
  eval_rollouts: 100
  eval_horizon: 50
  checkpoint_every: 25
