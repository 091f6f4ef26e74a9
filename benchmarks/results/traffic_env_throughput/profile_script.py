import sys, time, cProfile, pstats
import numpy as np, torch as th
th.set_num_threads(1)
from sb3_psgail.data.synthetic import synthetic_scenes
from sb3_psgail.traffic import TrafficVecEnv, make_traffic
scenes = synthetic_scenes()
model = sys.argv[1] if len(sys.argv) > 1 else "benchmarks/results/reproduce_small_v2_full/models/psgail_seed0.zip"
env = TrafficVecEnv(scenes, traffic=make_traffic(model), n_envs=1, horizon=100, seed=0, terminate_on_collision=False, terminate_on_offroad=False)
env.reset()
a = np.zeros((1, 2), np.float32)
for _ in range(30): env.step(a)
t = time.process_time()
for _ in range(300): env.step(a)
print("steps/cpu s", 300 / (time.process_time() - t))
pr = cProfile.Profile(time.process_time); pr.enable()
for _ in range(300): env.step(a)
pr.disable()
pstats.Stats(pr).sort_stats("tottime").print_stats(25)
