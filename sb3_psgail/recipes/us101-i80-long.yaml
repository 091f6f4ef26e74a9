# One driver for both roads: the settings of the long-horizon reproduction v6
# (benchmarks/results/long_horizon_v6_recdisc4/; arm v_recdisc4_lambda95 of benchmarks/realism/long_horizon_ablation.py,
# m_gamma95 with GAE lambda 0.95 and a discriminator over each vehicle's last 4 observation-action pairs), as options
# of `sb3-psgail train`, keeping the best checkpoint on selection scenes held out of training. Version 5 was a
# candidate that was not adopted (benchmarks/results/long_horizon_v5/). Bump `version` whenever `train` changes. A
# warm start from a saved model is one more option: `init_from: <model zip or pretrained name>` (the policy and
# discriminator weights, before training).
name: us101-i80-long
version: 6
description: >
  PS-GAIL on both roads in one env: the US-101 CommonRoad scenes (every 4th held out) and the I-80 leader-follower
  pairs (the latest fifth by start time held out; only each pair's follower is controlled and is an expert), half of
  the controlled vehicles on each road, episodes of up to 20 s following the data (at least 4 s), gamma 0.95, GAE
  lambda 0.95, a discriminator that scores each vehicle's last 4 observation-action pairs,
  curriculum 10 -> 30 agents per scene, the best of six checkpoints kept (scored on 2 more US-101 scenes and the
  latest 8 training pairs, held out). Judged by car following at 20 s on the held-out pairs and at 5 s with every
  vehicle controlled on the held-out US-101 scenes.
data: >
  both folders, with their options: ../shared/data/ngsim_us101_commonroad:0.5 and
  ../shared/data/ngsim_i80_pairs:0.5:controlled=follower:holdout=last:val_split=0.2 (the `data` option below, relative to the
  repository root as in this project's CI); give --data with the same options to use copies elsewhere
expected:
  wall_time: >
    444-697 s of training per model through `train --recipe us101-i80-long` (PS-GAIL 586 / 529 / 679 s for seeds
    0-2), two trainings side by side on 2 cores, partly next to other jobs; about 1 min more for the verdict
  validation: >
    US-101 at 5 s, every vehicle controlled, 100 windows: 5.68 +- 0.46 m over seeds 0-2 (5.93 / 5.97 / 5.15 m)
    against 6.15 m for constant velocity and 8.49 m for IDM + MOBIL, collision rate 0.0010, never off the road; I-80
    car following, 14 pairs, position RMSE at 20 s 5.3 +- 1.5 m against 48.7 m for constant velocity and 49.2 m for
    IDM, speed RMSE 0.63 m/s, no collision or off-road step
  source: benchmarks/results/long_horizon_v6_recdisc4/README.md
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
  iterations: 60
  n_slots: 200
  n_steps: 40
  horizon: 200
  min_horizon: 40
  agents_per_scene: 10
  curriculum_increment: 10
  curriculum_every: 20
  curriculum_max: 30
  gamma: 0.95
  gae_lambda: 0.95
  target_kl: 0.01
  disc_epochs: 10
  disc_batch_size: 1000
  disc_sequence_length: 4
  eval_rollouts: 100
  eval_horizon: 50
  checkpoint_every: 25
  keep_best: 10
  select_split: 0.15
  select_rollouts: 30
