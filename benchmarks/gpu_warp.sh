#!/bin/bash
# The Warp calls (issue 37). The first runs last of the four back-to-back calls that carry
# warp-lang (../shared/tools/warp-carry.sh; calls 1-3 `mkdir -p /tmp/wparts && cp .warp/k/*
# /tmp/wparts/`), with carry [".warp/4", ".gpu-wheels"]; later calls on the same warm machine find
# /tmp/pk ready. STAGES (run in order while TOTAL seconds last, each under its own timeout):
#   warp   Table I 15 x TRIALS under MJX's impl='warp' (Table I's config, seed 0: the same worlds
#          as table1.py's JAX run of that seed, so the two pair trial by trial)
#   warm   the same again, with the compilation caches that the first run left
#   jax    the same worlds under the JAX backend (the baseline on the same card)
#   big    BIG_TRIALS per object under Warp (15 x 667 = 10,005 closed-loop trials)
#   sim    bench_sim's full world at 1536 worlds under JAX and Warp (joints against each other)
# Results in $OUT.
set -u
if [ ! -d /tmp/pk/warp ]; then
  mkdir -p /tmp/wparts && cp .warp/4/* /tmp/wparts/ && bash /tmp/wparts/unpack.sh
  pip install -q --no-deps --target /tmp/pk .gpu-wheels/*.whl 2>&1 | tail -2
fi
export PYTHONPATH=/tmp/pk:$PWD PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee $OUT/card.txt
python -c "import jax, mujoco, warp; print(jax.__version__, jax.devices(), mujoco.__version__, 'warp', warp.__version__)"
start=$(date +%s)
left() { echo $(( ${TOTAL:-560} - ($(date +%s) - start) )); }
t1() {  # name impl trials
  local s=$(date +%s)
  timeout $(left) python benchmarks/table1.py --trials $3 --seed 0 --device gpu --impl $2 \
    --json $OUT/table1_$1_gpu.json 2>&1 | grep -v "^|" | tail -8
  echo "== table1 $1 ($2, $3 per object) took $(( $(date +%s) - s )) s; left $(left) s"
}
for stage in ${STAGES:-warp sim}; do
  [ $(left) -lt 60 ] && { echo "== $stage skipped: $(left) s left"; continue; }
  case $stage in
    warp) t1 warp warp ${TRIALS:-100} ;;
    warm) t1 warm warp ${TRIALS:-100} ;;
    jax) t1 jax jax ${TRIALS:-100} ;;
    big) t1 big warp ${BIG_TRIALS:-667} ;;
    sim) timeout $(left) python benchmarks/bench_sim.py --batch 1536 --steps 240 --warp 1536 \
      --cpu-batch 64 --trial-batch --objects table1 --clutter dense \
      --json-path $OUT/sim_warp_gpu.json 2>&1 | tail -12 ;;
  esac
done
echo "all took $(( $(date +%s) - start )) s"
