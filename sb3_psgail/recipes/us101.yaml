# The settings of benchmarks/reproduce_paper.py --scale small --critic-epochs 10 (as the flag was named then; the run in
# benchmarks/results/reproduce_small_v2_full/), as options of `sb3-psgail train`: phase 1 with the curriculum, then
# the fine-tune at gamma 0.99. Bump `version` whenever `train` changes.
name: us101
version: 2
description: >
  PS-GAIL on the 21 real NGSIM US-101 CommonRoad scenes (every 4th held out for the verdict, 2 more to select the
  checkpoint kept), 4 s windows, curriculum 10 -> 30 agents per scene, then a fine-tune at gamma 0.99 with 30
  agents: the reproduction's settings, keeping the best checkpoint.
data: the NGSIM US-101 CommonRoad folder (../shared/data/ngsim_us101_commonroad in this project's CI)
expected:
  wall_time: >
    22-25 min through `train --recipe us101` on 2 cores (seed 0: 22.3 min next to two to three other training
    processes; seeds 1 and 2: 24.8 and 25.0 min side by side)
  validation: >
    position RMSE at 4 s with every vehicle controlled, 5 validation scenes, 100 instances drawn with the training
    seed: 3.56 m vs 4.29 m for constant velocity (0.83x) on seed 0, 3.42 m vs 4.18 m (0.82x) on seed 1, 3.75 m vs
    4.23 m (0.89x) on seed 2; IDM + MOBIL 6.07-6.12 m; version 1 (the last iteration) gave 4.41 m on seed 0
  source: benchmarks/results/cli_runs_s7/README.md
train:
  algo: psgail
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
