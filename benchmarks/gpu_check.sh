#!/usr/bin/env bash
# GPU validation (issue 14) in one call: CUDA correctness (benchmarks/gpu_check.py), then the speed benchmarks at
# 576x320 (inference batch 1 in fp32 / bf16 / channels-last / torch.compile, training batch 12 fp32 / bf16).
# Every log goes to $OUT (default ./gpu_out). Sized for one H100 in well under 10 minutes.
#   bash benchmarks/gpu_check.sh            # on the GPU machine, from the repository root
#   bash benchmarks/gpu_check.sh --dry-run  # on a CPU: every step on tiny inputs, to test the script
set -uo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-gpu_out}
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1 PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
PY=${PYTHON:-python3}
if [ "${1:-}" = "--dry-run" ]; then
  DRY=--dry-run DEV=cpu SIZE=64x64 REPEAT=2 STEPS=1 BATCH=2 COMPILE=""
else
  DRY="" DEV=cuda SIZE=576x320 REPEAT=50 STEPS=10 BATCH=12 COMPILE="--compile"
  nvidia-smi > "$OUT/nvidia-smi.txt" 2>&1
fi
status=0
run() {  # run NAME CMD...: its output to $OUT/NAME.log and the terminal; a failure is remembered, the rest still runs
  local name=$1; shift
  echo "== $name: $*" | tee "$OUT/$name.log"
  local t0=$SECONDS
  "$@" 2>&1 | tee -a "$OUT/$name.log"
  local rc=${PIPESTATUS[0]}
  echo "== $name: exit $rc, $((SECONDS - t0)) s" | tee -a "$OUT/$name.log"
  [ "$rc" = 0 ] || status=1
}
run correctness $PY benchmarks/gpu_check.py $DRY --out "$OUT"
run infer_fp32 $PY benchmarks/bench_infer.py --device $DEV --size $SIZE --repeat $REPEAT
run infer_bf16 $PY benchmarks/bench_infer.py --device $DEV --size $SIZE --repeat $REPEAT --amp
run infer_bf16_cl $PY benchmarks/bench_infer.py --device $DEV --size $SIZE --repeat $REPEAT --amp --channels-last
if [ -n "$COMPILE" ]; then
  run infer_bf16_compile $PY benchmarks/bench_infer.py --device $DEV --size $SIZE --repeat $REPEAT --amp $COMPILE
fi
run train_fp32 $PY benchmarks/bench_train.py --device $DEV --size $SIZE --batch $BATCH --steps $STEPS
run train_bf16 $PY benchmarks/bench_train.py --device $DEV --size $SIZE --batch $BATCH --steps $STEPS --amp
echo "gpu_check.sh: $([ $status = 0 ] && echo 'every step ran' || echo 'a step FAILED') (logs in $OUT)"
exit $status
