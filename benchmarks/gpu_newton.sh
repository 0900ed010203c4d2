#!/bin/bash
# One device call (see ../shared/GPU.md): mjx.step of the paper's objects with 'fixed' and
# 'dense' clutter (CLUTTER), MJX's elliptic Newton step against sim.newton's, the processes
# compiling side by side and timed one at a time; then Table I dense 15 x TRIALS
# (RUN=main: the closed loop; RUN=blind: --params.no-retry --rounds 1) with the time left.
set -u
pip install -q --no-deps --target /tmp/pk .gpu-wheels/*.whl 2>&1 | tail -2
export PYTHONPATH=/tmp/pk:$PWD PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee $OUT/card.txt
start=$(date +%s)
if [ "${PROFILE:-1}" = 1 ]; then
  p="python benchmarks/profile_clutter.py --worlds ${WORLDS:-1024} --steps 20 --parts step --lock /tmp/gpu.lock"
  for c in ${CLUTTER:-fixed dense}; do
    $p --clutter $c --json-path $OUT/prof_$c.json > $OUT/prof_$c.log 2>&1 &
    $p --clutter $c --mjx-newton --json-path $OUT/prof_${c}_mjx.json > $OUT/prof_${c}_mjx.log 2>&1 &
  done
  # wait for the profiles, at most TP seconds (a plain `wait` has no limit)
  while [ $(( $(date +%s) - start )) -lt ${TP:-300} ] && [ -n "$(jobs -rp)" ]; do sleep 2; done
  for pid in $(jobs -rp); do kill $pid && echo "profile $pid stopped at ${TP:-300} s"; done
  grep -h "steps_per_s" $OUT/prof_*.log
  echo "profile took $(( $(date +%s) - start )) s"
fi
if [ -n "${RUN:-}" ]; then
  extra=""
  [ "$RUN" = blind ] && extra="--params.no-retry --rounds 1"
  left=$(( ${TOTAL:-570} - ($(date +%s) - start) ))
  timeout $left python benchmarks/table1.py --trials ${TRIALS:-100} --seed 0 --device gpu \
    --world.clutter dense $extra --json $OUT/table1_dense_$RUN.json 2>&1 | grep -v "^|" | tail -20
  echo "table1 $RUN took $(( $(date +%s) - start )) s in all"
  [ -f $OUT/table1_dense_$RUN.md ] && head -30 $OUT/table1_dense_$RUN.md
fi
