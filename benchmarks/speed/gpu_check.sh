#!/usr/bin/env bash
# The device check of issue 10, for a machine with a CUDA GPU (run from the repository root, in the project's venv):
# the CUDA-marked tests, then the 10 000-pair PS-GAIL iteration on CPU and on CUDA side by side. About 3-5 minutes.
# Writes benchmarks/results/gpu_check/{tests.txt,iteration_cpu.json,iteration_cuda.json} (or $OUT/... when set).
set -euo pipefail
out="${OUT:-benchmarks/results}/gpu_check"
mkdir -p "$out"
python -c "import torch; assert torch.cuda.is_available(), 'no CUDA device'; print(torch.cuda.get_device_name(0))" | tee "$out/device.txt"
OMP_NUM_THREADS=1 python -m pytest -q -x tests/adversarial/test_critic.py \
    tests/trpo_recurrent/test_trpo_recurrent.py -k "cuda or device" 2>&1 | tee "$out/tests.txt"
python benchmarks/speed/psgail_iteration.py --threads 1 --iterations 2 --device cpu --out "$out/iteration_cpu.json"
python benchmarks/speed/psgail_iteration.py --threads 1 --iterations 2 --device cuda --out "$out/iteration_cuda.json"
