#!/usr/bin/env bash
# GPU check (docs/training.md#devices): on a machine with an NVIDIA GPU, from the repository root:
#
#   bash scripts/gpu_check.sh   # PYTHON=... the interpreter, CLIP=... another clip, SKIP_INSTALL=1 no pip
#
# 1. installs the `gpu` extra (MuJoCo Warp) into the interpreter's environment;
# 2. runs the Warp correctness tests on CUDA (pytest -k warp, CONTRACK_WARP_DEVICE=cuda);
# 3. `contrack bench train` with the CUDA learner and Warp physics, and with the CUDA learner and C MuJoCo
#    physics on every core this process may use (8192 envs, 16 minibatches, 3 timed updates);
# 4. `contrack bench sim --physics warp` at 1024 / 4096 / 8192 envs;
# then prints ONE JSON line: every step with ok / rc / seconds, its JSON result (benches) or its last
# error line. Each step has its own timeout and the whole check stops starting steps after 8 minutes; a
# step that fails (no GPU, no warp backend in this build, no network for the install) is reported as
# failed and the check goes on. Progress goes to stderr.
set -u
cd "$(dirname "$0")/.."

BUDGET_S=${BUDGET_S:-470}
START=$(date +%s)
if [ -n "${PYTHON:-}" ]; then PY=$PYTHON; elif [ -x .venv/bin/python ]; then PY=.venv/bin/python; else PY=python3; fi
CLIP=${CLIP:-../shared/reference/clips/xhand/dexterhand-Cuboid_01-fps_20-xarm7_xhand-7824_7864.h5}
WORK=$(mktemp -d "${TMPDIR:-/tmp}/gpu_check.XXXXXX")
STEPS=()

# step NAME TIMEOUT_S CMD...: run CMD with a timeout (cut to the time left), stdout/stderr/rc/seconds to $WORK
step() {
  local name=$1 limit=$2
  shift 2
  STEPS+=("$name")
  local left=$((START + BUDGET_S - $(date +%s)))
  if [ "$left" -lt 15 ]; then
    echo "skipped: the 8-minute budget is spent" >"$WORK/$name.err"
    echo 124 >"$WORK/$name.rc"
    echo 0 >"$WORK/$name.s"
    echo "gpu_check: $name skipped (out of time)" >&2
    return
  fi
  [ "$limit" -gt "$left" ] && limit=$left
  echo "gpu_check: $name (<= ${limit}s) ..." >&2
  local t0
  t0=$(date +%s)
  timeout -k 5 "$limit" "$@" >"$WORK/$name.out" 2>"$WORK/$name.err"
  echo $? >"$WORK/$name.rc"
  echo $(($(date +%s) - t0)) >"$WORK/$name.s"
}

step nvidia_smi 20 nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
if [ "${SKIP_INSTALL:-0}" = 1 ]; then  # the environment already has the extra (or a dry run of the script)
  step install_gpu_extra 10 echo "skipped (SKIP_INSTALL=1)"
else
  step install_gpu_extra 120 "$PY" -m pip install -q -e ".[gpu]"
fi
step torch_cuda 30 "$PY" -c "import torch; assert torch.cuda.is_available(), 'torch sees no CUDA device'; print(torch.cuda.get_device_name(0))"
step warp_tests_cuda 90 env CONTRACK_WARP_DEVICE=cuda "$PY" -m pytest -q -x -k warp
TRAIN=(--envs 8192 --num-minibatches 16 --updates 3 --warmup 1 --json)
step bench_train_cuda_warp 80 "$PY" -m contrack.cli.main bench train "$CLIP" --device cuda --physics warp "${TRAIN[@]}"
step bench_train_cuda_c_all_cores 80 "$PY" -m contrack.cli.main bench train "$CLIP" --device cuda --physics mujoco --env-threads 0 "${TRAIN[@]}"
for n in 1024 4096 8192; do
  step "bench_sim_warp_$n" 40 "$PY" -m contrack.cli.main bench sim "$CLIP" --physics warp --envs "$n" --steps 20 --reps 2 --json
done

"$PY" - "$WORK" "$(($(date +%s) - START))" "${STEPS[@]}" <<'PYEOF'
import json
import sys
from pathlib import Path

work, total, names = Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3:]


def read(name: str, ext: str) -> str:
    path = work / f"{name}.{ext}"
    return path.read_text(errors="replace") if path.is_file() else ""


steps = {}
for name in names:
    rc = int(read(name, "rc").strip() or 1)
    out, err = read(name, "out").strip(), read(name, "err").strip()
    entry = {"ok": rc == 0, "rc": rc, "s": int(read(name, "s").strip() or 0)}
    if rc == 124 or rc == 137:
        entry["timed_out"] = True
    last = out.splitlines()[-1] if out else ""
    if rc == 0 and last.startswith("{"):
        try:
            entry["result"] = json.loads(last)
        except json.JSONDecodeError:
            entry["output"] = last[-300:]
    elif rc == 0:
        entry["output"] = last[-300:]
    if name.startswith("warp_tests") and rc == 0 and " passed" not in last:
        entry["ok"] = False  # every warp test skipped (or none collected): nothing was checked
        entry["error"] = f"no warp test ran: {last[-200:]}"
    if rc != 0:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        entry["error"] = (lines[-1] if lines else f"exit code {rc}")[-300:]
    steps[name] = entry
print(json.dumps({"check": "gpu_check", "total_s": total, "all_ok": all(s["ok"] for s in steps.values()), "steps": steps}))
PYEOF
rm -rf "$WORK"
