# What `sb3-psgail train` does with no arguments: the `train` block repeats the command's defaults (a test keeps the
# two equal), so `--recipe demo` and no recipe train the same model.
name: demo
version: 1
description: >
  PS-GAIL on the embedded synthetic traffic (dense, five lanes and an on-ramp, one minute), judged on a fresh
  recording of the next seed: the quick run that shows learning.
data: ""
expected:
  wall_time: not yet measured
  validation: not yet measured
train:
  algo: psgail
  iterations: 20
  n_slots: 50
  n_steps: 100
  horizon: 100
