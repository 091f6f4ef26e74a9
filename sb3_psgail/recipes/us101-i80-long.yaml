# One driver for both roads. These are the settings of the long-horizon work's second probe (4 s windows, gamma
# 0.99, 10 discriminator epochs, 150 iterations of 8 000 pairs, curriculum 10 -> 30 +10 every 50); they are meant to be
# replaced by its chosen defaults: edit the `train` block, bump `version`, and put the measured figures and their
# committed result folder under `expected`.
name: us101-i80-long
version: 1
description: >
  PS-GAIL on both roads in one env: the US-101 CommonRoad scenes and the I-80 leader-follower pairs, 4 s windows,
  gamma 0.99, curriculum 10 -> 30 agents per scene.
data: >
  both folders, comma-separated: ../shared/data/ngsim_us101_commonroad,../shared/data/ngsim_i80_pairs in this
  project's CI
expected:
  wall_time: not yet measured
  validation: not yet measured
train:
  algo: psgail
  iterations: 150
  n_slots: 200
  n_steps: 40
  horizon: 40
  agents_per_scene: 10
  curriculum_increment: 10
  curriculum_every: 50
  curriculum_max: 30
  gamma: 0.99
  target_kl: 0.01
  disc_epochs: 10
  disc_batch_size: 2000
  val_split: 0.25
  eval_rollouts: 100
  eval_horizon: 40
  checkpoint_every: 25
