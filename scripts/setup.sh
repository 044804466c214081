#!/usr/bin/env bash
# Idempotent setup for acrnav: everything a fresh machine needs beyond the Rust toolchain.
#   - libtorch 2.13.0 (CPU) from the PyPI wheel, laid out as a LIBTORCH folder for tch 0.26
#   - protoc (Debian protobuf-compiler), for the gRPC crates
#   - iproute2 (Debian), for the two-network-namespace test (as root)
# A second run checks and skips what is already there. Paths are relative to the repo root.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
deps="$root/.deps"
torch_version="2.13.0"
wheel_dir="$deps/torch-$torch_version"
libtorch="$deps/libtorch"

log() { printf '[setup] %s\n' "$*" >&2; }

mkdir -p "$deps"

# --- libtorch -----------------------------------------------------------------
if [ -f "$wheel_dir/.complete" ]; then
  log "torch $torch_version wheel already installed in $wheel_dir"
else
  log "installing torch==$torch_version (CPU libraries) into $wheel_dir"
  rm -rf "$wheel_dir"
  python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore --no-deps --target "$wheel_dir" \
    "torch==$torch_version" "nvidia-cuda-runtime==13.0.96.*" "nvidia-cuda-cupti==13.0.85.*"
  touch "$wheel_dir/.complete"
fi

torch_lib="$wheel_dir/torch/lib"
for f in libtorch_cpu.so libc10.so libtorch.so; do
  [ -e "$torch_lib/$f" ] || { log "missing $torch_lib/$f after install"; exit 1; }
done

if [ "$(cat "$libtorch/build-version" 2>/dev/null)" = "$torch_version" ] \
   && [ -e "$libtorch/lib/libtorch_cpu.so" ] && [ -e "$libtorch/include" ]; then
  log "LIBTORCH layout already present at $libtorch"
else
  log "laying out LIBTORCH at $libtorch"
  rm -rf "$libtorch"
  mkdir -p "$libtorch/lib"
  ln -s "$wheel_dir/torch/include" "$libtorch/include"
  for f in libtorch_cpu.so libc10.so libtorch.so; do
    ln -s "$torch_lib/$f" "$libtorch/lib/$f"
  done
  echo "$torch_version" > "$libtorch/build-version"
fi

# --- protoc -------------------------------------------------------------------
if command -v protoc >/dev/null 2>&1; then
  log "protoc present: $(protoc --version)"
else
  log "installing protoc (Debian protobuf-compiler)"
  export DEBIAN_FRONTEND=noninteractive
  apt-get install -y -qq protobuf-compiler >/dev/null 2>&1 \
    || { apt-get update -qq >/dev/null && apt-get install -y -qq protobuf-compiler >/dev/null; }
  log "protoc installed: $(protoc --version)"
fi

# --- iproute2 (ip netns, veth) for the two-host test ----------------------------
if command -v ip >/dev/null 2>&1; then
  log "ip present"
elif [ "$(id -u)" = 0 ]; then
  log "installing iproute2 (Debian), for the two-network-namespace test"
  export DEBIAN_FRONTEND=noninteractive
  apt-get install -y -qq iproute2 >/dev/null 2>&1 \
    || { apt-get update -qq >/dev/null && apt-get install -y -qq iproute2 >/dev/null; }
else
  log "ip not found and not root: the two-host test will fail (install iproute2)"
fi

log "done"
