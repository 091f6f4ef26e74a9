# What `sb3-psgail train` does with no arguments: the `train` block repeats the command's defaults (a test keeps the
# two equal), so `--recipe demo` and no recipe train the same model.
name: demo
version: 1
description: >
  PS-GAIL on the embedded synthetic traffic (dense, five lanes and an on-ramp, one minute), judged on a fresh
  recording of the next seed: the quick run that shows learning.
data: ""
expected:
  wall_time: >
    not yet measured to the end: about 2.8 s of CPU per iteration (single-threaded) in a run cut short, so about
    2.5-3 min next to one other busy process (an estimate from the CPU time)
  validation: >
    not yet measured to the end; at iteration 10 the progress line gave 6.64 m at 5 s against 6.74 m for constant
    velocity (5 rollouts)
  source: benchmarks/results/demo_verdict/README.md
train:
  algo: psgail
  iterations: 50
  n_slots: 80
  n_steps: 50
  horizon: 50
  agents_per_scene: 10
  curriculum_increment: 10
  curriculum_every: 15
  curriculum_max: 40
  disc_epochs: 10
  disc_batch_size: 1000
  eval_rollouts: 10
  eval_horizon: 50
