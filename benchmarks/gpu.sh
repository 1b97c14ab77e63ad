#!/usr/bin/env bash
# GPU throughput and GPU/CPU bit-identity of granjax's jax engine (benchmarks/gpu.py
# says what each JSON line measures). Installs nothing; runs granjax from this tree.
#
#   bash benchmarks/gpu.sh              # on the GPU machine, ~8 min (GRANJAX_GPU_BUDGET_S=480)
#   bash benchmarks/gpu.sh --dry-run    # CPU only, tiny sizes
#
# JSON lines go to stdout and, when OUT is set, to $OUT/gpu.jsonl; progress to stderr.
# Python: $PYTHON if set, else the project's .venv if there is one, else python3.
set -u
cd "$(dirname "${BASH_SOURCE[0]}")/.."
if [ -z "${PYTHON:-}" ]; then
    if [ -x .venv/bin/python ]; then PYTHON=.venv/bin/python; else PYTHON=python3; fi
fi
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
exec "$PYTHON" benchmarks/gpu.py "$@"
