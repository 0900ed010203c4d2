#!/bin/bash
# One device call (see ../shared/GPU.md): Table I 15 x TRIALS at SEED with the runs compared given
# as arguments (table1.py --compare: known labels or "LABEL: PATH=NUMBER ..."), on the same worlds,
# for at most T seconds (table1.py writes its JSON after every run, so a cut keeps what finished).
# EXTRA: further table1.py options (e.g. "--config.world.clutter sparse"). Run from the repository
# root on the device with .gpu-wheels carried; results land in $OUT/NAME.{json,md,png}.
#   TRIALS=20 SEED=1 NAME=sweep bash benchmarks/gpu_sweep.sh blind "oracle: contact.oracle=1"
set -u
pip install -q --no-deps --target /tmp/pk .gpu-wheels/*.whl 2>&1 | tail -2
export PYTHONPATH=/tmp/pk:$PWD PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee $OUT/card.txt
start=$(date +%s)
timeout ${T:-540} python benchmarks/table1.py --trials ${TRIALS:-20} --seed ${SEED:-1} --device gpu \
  ${EXTRA:-} --json $OUT/${NAME:-sweep}.json --compare "$@" 2>&1 | grep -v "^|" | tail -40
echo "took $(( $(date +%s) - start )) s"
