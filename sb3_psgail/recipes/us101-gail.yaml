# Single-agent GAIL with the schedule of the `us101` recipe (benchmarks/results/reproduce_small_v2_full/, algos gail).
name: us101-gail
version: 2
description: >
  GAIL (one controlled vehicle per scene) on the US-101 scenes of the `us101` recipe, with its schedule, split and
  checkpoint selection (version 2): PS-GAIL's single-agent baseline.
data: the NGSIM US-101 CommonRoad folder (../shared/data/ngsim_us101_commonroad in this project's CI)
expected:
  wall_time: >
    about 10 min per model on 2 cores with a second training on the other core (GAIL seeds 0-2: 450 s phase 1 + 140 s
    fine-tune + evaluation, 590-625 s in all), measured through benchmarks/reproduce_paper.py, not yet through
    `train --recipe`
  validation: >
    measured before version 2 (the last iteration kept, the 2 selection scenes trained on): position RMSE at 4 s
    with every vehicle controlled, 5 validation scenes, 100 instances: 3.74 +- 0.18 m over seeds 0-2 (3.58 / 3.71 / 3.92 m), against 4.29 m for constant velocity and 6.12 m for IDM + MOBIL
  source: benchmarks/results/reproduce_small_v2_full/SUMMARY.md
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
