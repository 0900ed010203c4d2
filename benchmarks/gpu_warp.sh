#!/bin/bash
# The Warp call (issue 37): run last of the four back-to-back calls that carry warp-lang
# (../shared/tools/warp-carry.sh; calls 1-3 `mkdir -p /tmp/wparts && cp .warp/k/* /tmp/wparts/`),
# with carry [".warp/4", ".gpu-wheels"]. Table I 15 x TRIALS under MJX's impl='warp' (Table I's
# config, seed 0: the same worlds as table1.py's JAX run of that seed, so the two pair trial by
# trial), then, with the time left, bench_sim's full world at 1536 worlds under JAX and Warp
# (their joints against each other). Results in $OUT. T1 / TOTAL: seconds for Table I / all.
set -u
mkdir -p /tmp/wparts && cp .warp/4/* /tmp/wparts/ && bash /tmp/wparts/unpack.sh
pip install -q --no-deps --target /tmp/pk .gpu-wheels/*.whl 2>&1 | tail -2
export PYTHONPATH=/tmp/pk:$PWD PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee $OUT/card.txt
python -c "import jax, mujoco, warp; print(jax.__version__, jax.devices(), mujoco.__version__, 'warp', warp.__version__)"
start=$(date +%s)
timeout ${T1:-400} python benchmarks/table1.py --trials ${TRIALS:-100} --seed 0 --device gpu \
  --impl warp --json $OUT/table1_warp_gpu.json 2>&1 | grep -v "^|" | tail -20
echo "table1 (warp) took $(( $(date +%s) - start )) s"
left=$(( ${TOTAL:-560} - ($(date +%s) - start) ))
echo "left $left s"
if [ $left -gt 90 ]; then
  timeout $left python benchmarks/bench_sim.py --batch 1536 --steps 240 --warp 1536 \
    --cpu-batch 64 --trial-batch --objects table1 --clutter dense \
    --json-path $OUT/sim_warp_gpu.json 2>&1 | tail -12
fi
echo "all took $(( $(date +%s) - start )) s"
