#!/bin/bash
# One device call (see ../shared/GPU.md): Table I 15 x 100, then the transport task with the
# time left. Run from the repository root on the device with .gpu-wheels carried (made here by
# ../shared/tools/gpu-wheels.sh .gpu-wheels mujoco-mjx trimesh tyro docstring-parser typeguard
# typing-extensions shtab); results land in $OUT. T1 / TOTAL: seconds for Table I / all.
set -u
pip install -q --no-deps --target /tmp/pk .gpu-wheels/*.whl 2>&1 | tail -2
export PYTHONPATH=/tmp/pk:$PWD PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee $OUT/card.txt
python -c "import jax, mujoco; print(jax.__version__, jax.devices(), mujoco.__version__)"
start=$(date +%s)
timeout ${T1:-450} python benchmarks/table1.py --trials ${TRIALS:-100} --seed 0 --device gpu --json $OUT/table1_gpu.json 2>&1 | tail -40
echo "table1 took $(( $(date +%s) - start )) s"
left=$(( ${TOTAL:-540} - ($(date +%s) - start) ))
echo "left $left s"
if [ $left -gt 120 ]; then
  timeout $left python benchmarks/transport.py --trials ${TTRIALS:-10} --seed 0 --device gpu --json $OUT/transport_gpu.json 2>&1 | tail -30
fi
echo "all took $(( $(date +%s) - start )) s"
