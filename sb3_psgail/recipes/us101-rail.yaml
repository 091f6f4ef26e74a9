# RAIL (reward-augmented PS-GAIL) with the schedule of the `us101` recipe: the env's collision, offroad and
# hard-brake penalties added to the discriminator's reward with weight 1.
name: us101-rail
version: 2
description: >
  RAIL (PS-GAIL plus penalties for collision, going offroad and hard braking, weight 1) on the US-101 scenes of the
  `us101` recipe, with its schedule, split and checkpoint selection (version 2).
data: the NGSIM US-101 CommonRoad folder (../shared/data/ngsim_us101_commonroad in this project's CI)
expected:
  wall_time: >
    about 26 min on 2 cores with a second training on the other core (1 568 s wall, 1 305 s CPU, seed 0, through
    `sb3-psgail train --recipe us101-rail`)
  validation: >
    position RMSE at 4 s with every vehicle controlled, 5 validation scenes, 100 instances, seed 0: 3.57 m (0.83x
    constant velocity's 4.29 m; IDM + MOBIL 6.12 m); collision 0.6 % of steps, offroad 0.0 %, hard brake 0.0 %;
    iteration 60 of 350 kept
  source: benchmarks/results/cli_runs_s7/README.md
train:
  algo: rail
  penalty_weight: 1.0
  iterations: 300
  n_slots: 100
  n_steps: 40
  horizon: 40
  agents_per_scene: 10
  curriculum_increment: 10
  curriculum_every: 100
  curriculum_max: 30
  gamma: 0.95
  target_kl: 0.01
  disc_epochs: 10
  disc_batch_size: 1000
  finetune_iterations: 50
  finetune_gamma: 0.99
  finetune_n_steps: 80
  finetune_agents: 30
  val_split: 0.25
  eval_rollouts: 100
  eval_horizon: 40
  checkpoint_every: 25
  keep_best: 10
  select_split: 0.15
  select_rollouts: 20
