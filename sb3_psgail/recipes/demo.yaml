# What `sb3-psgail train` does with no arguments: the `train` block repeats the command's defaults (a test keeps the
# two equal), so `--recipe demo` and no recipe train the same model.
name: demo
version: 2
description: >
  PS-GAIL on the embedded synthetic traffic (dense, five lanes and an on-ramp, one minute), judged on a fresh
  recording of the next seed: the quick run that shows learning.
data: ""
expected:
  wall_time: >
    80-110 s of CPU on one thread, 1.4-2 min wall next to other busy processes (seeds 0-2)
  validation: >
    position RMSE at 5 s on the fresh recording of seed 1, 10 rollouts, every vehicle controlled: 0.84-0.93x
    constant velocity's over seeds 0-2 (seed 0: 5.93 m against 6.58 m); the previous 50 iterations of 10
    discriminator epochs gave 0.66-1.01x and did not beat it on seed 0
  source: benchmarks/results/demo_defaults/README.md
train:
  algo: psgail
  iterations: 70
  n_slots: 80
  n_steps: 50
  horizon: 50
  agents_per_scene: 10
  curriculum_increment: 10
  curriculum_every: 15
  curriculum_max: 40
  disc_epochs: 5
  disc_batch_size: 1000
  eval_rollouts: 10
  eval_horizon: 50
