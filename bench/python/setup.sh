#!/usr/bin/env bash
# Idempotent setup for bench/python/td3_update_bench.py (PyTorch side of the TD3 learner benchmark).
#
# The torch 2.13.0 wheel that scripts/setup.sh lays out in .deps/torch-2.13.0 is PyPI's Linux
# x86_64 wheel, i.e. the CUDA 13 build, installed with --no-deps. Rust/tch only links
# libtorch_cpu.so + libc10.so, which need nothing else, but Python's torch._C links
# libtorch_cuda.so and so needs the CUDA runtime libraries at import time, even on a CPU-only
# machine (they are loaded, never used). It also needs torch's pure-Python dependencies.
#
# Installs, with --no-deps and exact pins (the versions pip resolves for torch==2.13.0), into
# folders separate from the system site-packages:
#   .deps/pydeps          torch's pure-Python deps (typing_extensions, sympy, ...)
#   .deps/torch-cuda-libs the NVIDIA runtime-library wheels torch._C links against (~3 GB on disk)
# A second run checks the marker files and skips. Prints the PYTHONPATH to use.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
deps="$root/.deps"
torch_dir="$deps/torch-2.13.0"
pydeps="$deps/pydeps"
cudalibs="$deps/torch-cuda-libs"

log() { printf '[bench-setup] %s\n' "$*" >&2; }

pure_python=(
  "typing_extensions==4.16.0"
  "filelock==4.4.1"
  "sympy==1.14.0"
  "mpmath==1.3.0"
  "networkx==3.6.1"
  "jinja2==3.1.6"
  "MarkupSafe==3.0.4"
  "fsspec==2026.9.0"
)

# nvidia-cuda-runtime and nvidia-cuda-cupti are already in $torch_dir (scripts/setup.sh).
cuda_wheels=(
  "nvidia-cublas==13.1.1.3"
  "nvidia-cuda-nvrtc==13.0.88"
  "nvidia-cufft==12.0.0.61"
  "nvidia-cufile==1.15.1.6"
  "nvidia-curand==10.4.0.35"
  "nvidia-cusolver==12.0.4.66"
  "nvidia-cusparse==12.6.3.3"
  "nvidia-nvjitlink==13.5.37"
  "nvidia-cudnn-cu13==9.20.0.48"
  "nvidia-cusparselt-cu13==0.8.1"
  "nvidia-nccl-cu13==2.29.7"
  "nvidia-nvshmem-cu13==3.4.5"
)

[ -e "$torch_dir/torch/__init__.py" ] || { log "missing $torch_dir; run scripts/setup.sh first"; exit 1; }

install_into() {  # install_into DIR PKG...
  local dir="$1"; shift
  local want; want="$(printf '%s\n' "$@")"
  if [ -f "$dir/.complete" ] && [ "$(cat "$dir/.complete")" = "$want" ]; then
    log "already installed in $dir"
    return
  fi
  log "installing into $dir: $*"
  rm -rf "$dir"
  python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore \
    --no-deps --target "$dir" "$@"
  printf '%s\n' "$want" > "$dir/.complete"
}

install_into "$pydeps" "${pure_python[@]}"
install_into "$cudalibs" "${cuda_wheels[@]}"

pp="$torch_dir:$pydeps:$cudalibs"
if PYTHONPATH="$pp" python3 -c 'import torch; torch.zeros(1)' ; then
  log "torch imports"
else
  log "torch still fails to import with PYTHONPATH=$pp"; exit 1
fi
log "done; run from $root with:"
echo "PYTHONPATH=$pp python3 bench/python/td3_update_bench.py --seconds 20 --json results/python-td3-bench.json"
