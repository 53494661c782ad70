#!/usr/bin/env bash
# The CUDA path in one command, on a GPU machine with the repository and nothing else (issue 23):
# CUDA PyTorch from the project's pins, the CUDA-only tests, `croprl bench --device cuda` at 1024,
# 4096 and 16384 envs, NCCL under torchrun, and the paper preset trained on CUDA for up to 10 minutes
# with its time to the training field's 15/15; every figure in one JSON file. Each step has its own
# timeout and the whole stays within --budget-s; a failed step records its error in the JSON and the
# next one runs. docs/simulator.md, "Checking the CUDA path", says what each figure is.
#
#   scripts/gpu_check.sh [--wheelhouse DIR] [--venv DIR] [--python PY] [--budget-s S] [--train-s S]
#                        [--skip STEP,...] [--json FILE] [--work DIR] [--cpu]
#
# PyTorch, the first of: --wheelhouse DIR holding torch 2.13.0 (and all it needs) installs offline
# into --venv (.venv-gpu); --wheelhouse DIR without torch adds its wheels to --python's own CUDA
# PyTorch (python3: a GPU image's); a venv (--venv, .venv-gpu, .venv) whose torch sees CUDA; python3
# itself if it has every package; PyPI (its plain torch==2.13.0 on Linux x86_64 is the CUDA build)
# into --venv; else one line says what is missing. --cpu: every step at tiny sizes on the CPU in the
# existing .venv (tests/test_gpu_check.py). Steps: setup tests bench collective torchrun train.
set -uo pipefail  # no -e: a failed step is recorded and the next one runs
HERE=$PWD
cd "$(dirname "$0")/.." || exit 2

MODE=cuda WHEELHOUSE="" VENV="" BASE_PY=python3 BUDGET_S="" TRAIN_S=600 SKIP="" JSON="" WORK=gpu_check
RESERVE_S=20  # s kept for writing the JSON at the end
KILL_S=30     # s a step may take past its limit before `timeout` kills it outright

die() {
  echo "gpu_check: error: $*" >&2
  exit 2
}

need_value() {
  [[ $# -ge 2 && -n $2 && $2 != --* ]] || die "$1 needs a value (see --help)"
}

# a path given on the command line, from where the script was started (it runs in the repository)
from_here() {
  if [[ $1 == /* ]]; then echo "$1"; else echo "$HERE/$1"; fi
}

while (($#)); do
  case $1 in
    --wheelhouse) need_value "$@"; WHEELHOUSE=$(from_here "$2"); shift 2 ;;
    --venv) need_value "$@"; VENV=$(from_here "$2"); shift 2 ;;
    --python) need_value "$@"; BASE_PY=$2; shift 2 ;;
    --budget-s) need_value "$@"; BUDGET_S=$2; shift 2 ;;
    --train-s) need_value "$@"; TRAIN_S=$2; shift 2 ;;
    --skip) need_value "$@"; SKIP=$2; shift 2 ;;
    --json) need_value "$@"; JSON=$(from_here "$2"); shift 2 ;;
    --work) need_value "$@"; WORK=$(from_here "$2"); shift 2 ;;
    --cpu) MODE=cpu; shift ;;
    -h | --help) sed -n '2,17p' "$0" | cut -c3-; exit 0 ;;
    *) die "unknown option $1 (see --help)" ;;
  esac
done
if [[ -z $BUDGET_S ]]; then
  if [[ $MODE == cpu ]]; then BUDGET_S=300; else BUDGET_S=720; fi  # 12 min on a GPU
fi
[[ $BUDGET_S =~ ^[0-9]+$ ]] || die "--budget-s must be whole seconds, got $BUDGET_S"
[[ $TRAIN_S =~ ^[0-9]+$ ]] || die "--train-s must be whole seconds, got $TRAIN_S"
IFS=, read -ra SKIPPED <<<"$SKIP"
for step in "${SKIPPED[@]}"; do
  [[ " setup tests bench collective torchrun train " == *" $step "* && $step != setup ]] ||
    die "--skip takes tests, bench, collective, torchrun or train, got $step"
done
if [[ -n $WHEELHOUSE ]]; then
  [[ $MODE == cuda ]] || die "--wheelhouse installs CUDA PyTorch; --cpu uses the existing .venv"
  compgen -G "$WHEELHOUSE/*.whl" >/dev/null || die "--wheelhouse $WHEELHOUSE holds no wheels"
fi
if [[ -z $JSON ]]; then
  if [[ -n ${OUT:-} ]]; then JSON=$OUT/gpu_check.json; else JSON=gpu_check.json; fi
fi
command -v timeout >/dev/null || die "needs coreutils' timeout"

STARTED=$(date +%s.%N)
export PYTHONUNBUFFERED=1
mkdir -p "$WORK/logs" || die "cannot create $WORK"
WORK=$(cd "$WORK" && pwd)
export PYTHONPATH=$PWD/src${PYTHONPATH:+:$PYTHONPATH}  # the checkout's croprl is what is checked
rm -rf "${WORK:?}/logs/"* "$WORK/runs" "$WORK/site" "$WORK/steps.tsv" "$WORK/device.json" "$WORK/tests.xml"
STEPS=$WORK/steps.tsv

# one line of steps.tsv: name, exit status ("skip": not run), start (s since the epoch), wall s,
# limit s, a note (how it was set up, or why it was skipped), the command
record() {
  printf '%s\t%s\t%s\t%s\t%s\t%s\t%s\n' "$@" >>"$STEPS"
}

# s a step may run: its cap, or what the budget has left after the JSON and a kill's grace
limit() {
  local room=$((BUDGET_S - SECONDS - RESERVE_S - KILL_S))
  echo $(($1 < room ? $1 : room))
}

skipped() {
  [[ ",$SKIP," == *",$1,"* ]]
}

# run_step NAME LIMIT_S SIGNAL -- COMMAND...: COMMAND under `timeout`, its stdout and stderr in logs/
run_step() {
  local name=$1 cap=$2 signal=$3 t0 s0=$SECONDS rc
  shift 4
  if skipped "$name"; then
    record "$name" skip "$STARTED" 0 0 "--skip $name" "$*"
    return 0
  fi
  if ((cap < 10)); then
    record "$name" skip "$STARTED" 0 "$cap" "no time left in the ${BUDGET_S} s budget" "$*"
    echo "gpu_check: $name skipped: no time left in the ${BUDGET_S} s budget"
    return 0
  fi
  echo "gpu_check: $name (at most $cap s): $*"
  t0=$(date +%s.%N)
  timeout -s "$signal" -k "$KILL_S" "$cap" "$@" >"$WORK/logs/$name.out" 2>"$WORK/logs/$name.err"
  rc=$?
  record "$name" "$rc" "$t0" "$((SECONDS - s0))" "$cap" "" "$*"
  echo "gpu_check: $name: exit status $rc after $((SECONDS - s0)) s"
}

has_gpu() {
  nvidia-smi -L 2>/dev/null | grep -q '^GPU' || compgen -G '/dev/nvidia[0-9]*' >/dev/null
}

# sees_cuda PY: whether PY's torch sees a CUDA device
sees_cuda() {
  command -v "$1" >/dev/null && "$1" -c 'import sys, torch; sys.exit(0 if torch.cuda.is_available() else 1)' 2>/dev/null
}

# missing PY: the modules the steps need that PY cannot import (croprl itself comes from src/), each
# by the name of the module that is not there (a dependency of a dependency names itself)
missing() {
  "$1" -c 'import importlib
gone = []
for name in ("torch numba yaml pytest embreex git rsl_rl tensordict tensorboard.backend.event_processing"
             ".event_accumulator torch.utils.tensorboard croprl.learn.runner croprl.learn.bench").split():
    try:
        importlib.import_module(name)
    except ImportError as error:
        gone.append(error.name or name)
print(" ".join(dict.fromkeys(gone)))' 2>/dev/null || echo "(it does not run)"
}

# venv_install VENV FROM: croprl[sim], pytest and embreex into VENV, from a wheelhouse directory or "pypi"
venv_install() {
  local venv=$1 from=(--no-index --find-links "$2")
  [[ $2 == pypi ]] && from=(--index-url https://pypi.org/simple)
  [[ -x $venv/bin/python ]] || timeout 120 "$BASE_PY" -m venv "$venv" || return 1
  venv_pip() {
    timeout "$(limit 420)" "$venv/bin/python" -m pip install --progress-bar off -c constraints.txt "${from[@]}" "$@"
  }
  venv_pip -e ".[sim]" pytest embreex || return 1
  # a CPU build already in the venv satisfies torch==2.13.0 too: the CUDA wheel replaces it
  if ! "$venv/bin/python" -c 'import sys, torch; sys.exit(0 if torch.version.cuda else 1)'; then
    venv_pip --force-reinstall torch==2.13.0 || return 1
  fi
}

# sets PY (the interpreter every step runs) and HOW (how it was found or made); PYTHONPATH holds
# src/ (the checkout's croprl is what is checked) and, for carried wheels, $WORK/site
setup() {
  if [[ $MODE == cpu ]]; then
    PY=${VENV:-.venv}/bin/python HOW="the existing ${VENV:-.venv} (CPU)"
    [[ -x $PY ]] || { echo "no ${VENV:-.venv} to run in (make install makes one)" >&2; return 1; }
  else
    # before any install: a CPU machine would fetch gigabytes of CUDA libraries for nothing
    has_gpu || { echo "no NVIDIA GPU on this machine (nvidia-smi lists none); --cpu checks the CPU path" >&2; return 1; }
    if [[ -n $WHEELHOUSE ]] && compgen -G "$WHEELHOUSE/torch-2.13.0-*.whl" >/dev/null; then
      VENV=${VENV:-.venv-gpu}
      PY=$VENV/bin/python HOW="installed offline from $WHEELHOUSE into $VENV"
      venv_install "$VENV" "$WHEELHOUSE" || { echo "pip could not install from $WHEELHOUSE (logs/setup.out)" >&2; return 1; }
    elif [[ -n $WHEELHOUSE ]]; then  # no torch in it: the packages that --python's CUDA PyTorch lacks
      PY=$BASE_PY HOW="$BASE_PY's own PyTorch, with the wheels in $WHEELHOUSE"
      sees_cuda "$PY" || { echo "$PY's torch sees no CUDA device, and $WHEELHOUSE holds no torch-2.13.0 wheel" >&2; return 1; }
      timeout "$(limit 180)" "$PY" -m pip install --no-index --no-deps --no-compile --target "$WORK/site" \
        "$WHEELHOUSE"/*.whl || { echo "pip could not install $WHEELHOUSE's wheels (logs/setup.out)" >&2; return 1; }
      PYTHONPATH=$WORK/site:$PYTHONPATH
    else
      local candidate
      for candidate in ${VENV:+"$VENV"} .venv-gpu .venv; do
        if sees_cuda "$candidate/bin/python"; then
          PY=$candidate/bin/python HOW="the existing $candidate"
          break
        fi
      done
      if [[ -z $HOW ]] && sees_cuda "$BASE_PY" && [[ -z $(missing "$BASE_PY") ]]; then
        PY=$BASE_PY HOW="$BASE_PY's own PyTorch and packages"
      fi
      if [[ -z $HOW ]]; then
        VENV=${VENV:-.venv-gpu}
        PY=$VENV/bin/python
        command -v "$BASE_PY" >/dev/null || { echo "no $BASE_PY to make a venv with (--python PY)" >&2; return 1; }
        if ! timeout 20 "$BASE_PY" -c 'import urllib.request as u; u.urlopen("https://pypi.org/simple/torch/", timeout=15)' \
          >/dev/null 2>&1; then
          local lacks
          lacks=$(missing "$BASE_PY")
          echo "no PyTorch that sees CUDA with croprl's packages: no --wheelhouse DIR, no venv whose torch sees CUDA, $BASE_PY" \
            "lacks ${lacks:-nothing but CUDA}, and PyPI cannot be reached (docs/simulator.md: Checking the CUDA path)" >&2
          return 1
        fi
        HOW="installed from PyPI into $VENV"
        venv_install "$VENV" pypi || { echo "pip could not install from PyPI (logs/setup.out)" >&2; return 1; }
      fi
    fi
    sees_cuda "$PY" || { echo "$PY's torch sees no CUDA device (a pip config with a CPU index? use --wheelhouse)" >&2; return 1; }
  fi
  local lacks
  lacks=$(missing "$PY")
  [[ -z $lacks ]] || { echo "$PY cannot import $lacks (docs/simulator.md: Checking the CUDA path)" >&2; return 1; }
}

summarize() {
  local py=${PY:-$BASE_PY}
  command -v "$py" >/dev/null || py=$BASE_PY
  if command -v "$py" >/dev/null; then
    "$py" scripts/gpu_check.py summarize "$WORK" "$JSON" --mode "$MODE" --budget-s "$BUDGET_S" --started "$STARTED"
    status=$?
  else  # no Python at all: the one line that says why, as JSON
    mkdir -p "$(dirname "$JSON")"
    printf '{"check": "croprl scripts/gpu_check.sh", "mode": "%s", "failed": ["setup"], "error": "no %s"}\n' \
      "$MODE" "$BASE_PY" >"$JSON"
    status=1
  fi
  if [[ -n ${OUT:-} ]]; then  # one file beside the JSON: what comes back from $OUT is counted in files
    local log
    for log in "$WORK"/logs/*; do
      [[ -s $log ]] && printf '==> %s <==\n%s\n' "${log##*/}" "$(tail -n 300 "$log")"
    done >"$OUT/gpu_check_logs.txt"
  fi
  echo "gpu_check: wrote $JSON (logs and runs in $WORK/)"
  exit "$status"
}

# -- setup ------------------------------------------------------------------------------------
echo "gpu_check: $MODE mode, budget $BUDGET_S s, figures to $JSON"
s0=$SECONDS t0=$(date +%s.%N) HOW="" PY=""
setup >"$WORK/logs/setup.out" 2>"$WORK/logs/setup.err"
rc=$?
record setup "$rc" "$t0" "$((SECONDS - s0))" "$BUDGET_S" "$HOW" "setup"
if ((rc != 0)); then
  echo "gpu_check: error: $(grep -v '^\s*$' "$WORK/logs/setup.err" | tail -1)" >&2
  summarize
fi
echo "gpu_check: setup: $HOW ($((SECONDS - s0)) s)"
"$PY" scripts/gpu_check.py device >"$WORK/device.json" 2>>"$WORK/logs/setup.err"
GPUS=$(grep -o '"capability"' "$WORK/device.json" | wc -l)  # one a GPU torch sees
((GPUS > 0)) || GPUS=1

# -- the steps, training last: it takes what the budget has left, up to --train-s -------------
if [[ $MODE == cuda ]]; then
  TESTS=(-k "cuda or backends_are_identical or torch_lidar_backend")
  BENCH=(--device cuda --envs 1024,4096,16384 --update-steps 5)
  BACKEND=nccl NPROC=$GPUS
  DEVICE=cuda
  TRAIN=(--device cuda --set eval.trials=15)  # the periodic evaluation's 15 trials: "15/15" is every one
  SHORT=(--device cuda --iterations 2)
  TRAIN_CAP=$TRAIN_S
else  # tiny sizes: each step's plumbing, in about a minute on a 2-core CPU
  TESTS=(-k cuda)
  BENCH=(--device cpu --envs 64 --steps 2 --peer-envs 64 --update-steps 1)
  BACKEND=gloo NPROC=2  # two processes: croprl's gloo process group (one process opens none)
  DEVICE=cpu
  TRAIN=(--device cpu --num-envs 16 --iterations 1 --set eval.trials=2 --set eval.length=5)
  SHORT=(--device cpu --num-envs 4 --iterations 1 --set eval.trials=1 --set eval.length=2)
  TRAIN_CAP=$((TRAIN_S < 120 ? TRAIN_S : 120))
fi

run_step tests "$(limit 240)" TERM -- "$PY" -m pytest tests/test_lidar.py tests/test_env_backends.py -q -rs \
  -p no:cacheprovider "${TESTS[@]}" --junitxml="$WORK/tests.xml"
run_step bench "$(limit 240)" TERM -- "$PY" -m croprl.cli bench "${BENCH[@]}" --json
run_step collective "$(limit 90)" TERM -- env NCCL_DEBUG=VERSION "$PY" -m torch.distributed.run --standalone \
  --nproc_per_node="$NPROC" scripts/gpu_check.py collective --backend "$BACKEND" --device "$DEVICE"
run_step torchrun "$(limit 180)" TERM -- env NCCL_DEBUG=VERSION "$PY" -m torch.distributed.run --standalone \
  --nproc_per_node="$NPROC" -m croprl.learn.train --preset paper "${SHORT[@]}" --set final_eval.trials=0 \
  --runs-dir "$WORK/runs" --name torchrun
# stopped by SIGINT at its limit (the expected end on a GPU): its TensorBoard events hold all but
# the last 10 s (rsl-rl's writer flushes every 10 s)
run_step train "$(limit "$TRAIN_CAP")" INT -- "$PY" -m croprl.cli train --preset paper "${TRAIN[@]}" \
  --set final_eval.trials=0 --runs-dir "$WORK/runs" --name train
summarize
