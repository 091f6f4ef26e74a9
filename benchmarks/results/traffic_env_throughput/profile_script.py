"""Profile one Traffic-v0 step loop: 300 steps timed, then 300 steps under cProfile (sorted by own time)."""

import cProfile
import pstats
import sys
import time

import numpy as np
import torch as th

from sb3_psgail.data.synthetic import synthetic_scenes
from sb3_psgail.traffic import TrafficVecEnv, make_traffic

th.set_num_threads(1)

scenes = synthetic_scenes()
model = sys.argv[1] if len(sys.argv) > 1 else "benchmarks/results/reproduce_small_v2_full/models/psgail_seed0.zip"
env = TrafficVecEnv(
    scenes,
    traffic=make_traffic(model),
    n_envs=1,
    horizon=100,
    seed=0,
    terminate_on_collision=False,
    terminate_on_offroad=False,
)
env.reset()
a = np.zeros((1, 2), np.float32)
for _ in range(30):
    env.step(a)
t = time.process_time()
for _ in range(300):
    env.step(a)
print("steps/cpu s", 300 / (time.process_time() - t))
pr = cProfile.Profile(time.process_time)
pr.enable()
for _ in range(300):
    env.step(a)
pr.disable()
pstats.Stats(pr).sort_stats("tottime").print_stats(25)
