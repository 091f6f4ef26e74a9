# Single-agent GAIL with the schedule of the `us101` recipe (benchmarks/results/reproduce_small_v2_full/, algos gail).
name: us101-gail
version: 2
description: >
  GAIL (one controlled vehicle per scene) on the US-101 scenes of the `us101` recipe, with its schedule, split and
  checkpoint selection (version 2): PS-GAIL's single-agent baseline.
data: the NGSIM US-101 CommonRoad folder (../shared/data/ngsim_us101_commonroad in this project's CI)
expected:
  wall_time: >
    about 26 min on 2 cores with a second training on the other core (1 553 s wall, 1 290 s CPU, seed 0, through
    `sb3-psgail train --recipe us101-gail`)
  validation: >
    position RMSE at 4 s with every vehicle controlled, 5 validation scenes, 100 instances, seed 0: 3.65 m (0.85x
    constant velocity's 4.29 m; IDM + MOBIL 6.12 m); collision 0.8 % of steps, offroad 0.0 %, hard brake 0.0 %;
    iteration 180 of 350 kept
  source: benchmarks/results/cli_runs_s7/README.md
train:
  algo: gail
  iterations: 300
  n_slots: 100
  n_steps: 40
  horizon: 40
  gamma: 0.95
  target_kl: 0.01
  disc_epochs: 10
  disc_batch_size: 1000
  finetune_iterations: 50
  finetune_gamma: 0.99
  finetune_n_steps: 80
  val_split: 0.25
  eval_rollouts: 100
  eval_horizon: 40
  checkpoint_every: 25
  keep_best: 10
  select_split: 0.15
  select_rollouts: 20
