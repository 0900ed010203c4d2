#!/bin/bash
# One device call (see ../shared/GPU.md): Table I 15 x TRIALS (with ABLATION=1 also its ablation
# rows, as many as T1 lets finish), then, with the time left, bench_sim (BENCH=sim) or the
# transport task (BENCH=transport, the default). Run from the repository root on the device with
# .gpu-wheels carried (made here by ../shared/tools/gpu-wheels.sh .gpu-wheels mujoco-mjx trimesh
# tyro docstring-parser typeguard typing-extensions shtab); results land in $OUT (the GPU's use
# once a second in $OUT/dmon.txt). T1 / TOTAL: seconds for Table I / all.
set -u
pip install -q --no-deps --target /tmp/pk .gpu-wheels/*.whl 2>&1 | tail -2
export PYTHONPATH=/tmp/pk:$PWD PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee $OUT/card.txt
python -c "import jax, mujoco; print(jax.__version__, jax.devices(), mujoco.__version__)"
python -c "import warp; print('warp', warp.__version__)" 2>&1 | tail -1  # MJX impl='warp' needs it
nvidia-smi dmon -s um -o T > $OUT/dmon.txt 2>&1 &
dmon=$!
start=$(date +%s)
extra=""
[ "${ABLATION:-0}" = 1 ] && extra="--ablation"
[ -n "${COMPARE:-}" ] && extra="$extra --compare $COMPARE"  # e.g. COMPARE='blind "old perception"'
eval timeout ${T1:-450} python benchmarks/table1.py --trials ${TRIALS:-100} --seed 0 --device gpu $extra --json $OUT/table1_gpu.json 2>&1 | grep -v "^|" | tail -30
echo "table1 took $(( $(date +%s) - start )) s"
[ -f $OUT/table1_gpu.md ] && cat $OUT/table1_gpu.md | tail -25
left=$(( ${TOTAL:-540} - ($(date +%s) - start) ))
echo "left $left s"
if [ $left -gt 120 ]; then
  if [ "${BENCH:-transport}" = none ]; then
    :
  elif [ "${BENCH:-transport}" = sim ]; then
    timeout $left python benchmarks/bench_sim.py --batch 4096 --steps 120 --cpu-batch 256 --trial-batch 1024 --json-path $OUT/sim_gpu.json 2>&1 | tail -12
  else
    timeout $left python benchmarks/transport.py --trials ${TTRIALS:-10} --seed 0 --device gpu --json $OUT/transport_gpu.json 2>&1 | tail -30
  fi
fi
kill $dmon
echo "all took $(( $(date +%s) - start )) s"
