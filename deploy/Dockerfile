# syntax=docker/dockerfile:1
# One image for every acrnav component: replay-server, learner, actor-worker and the acrnav CLI.
#
# Build from the repository root (the context is the repo; deploy/Dockerfile.dockerignore keeps
# target/, .deps/, runs/ and .git/ out of it; BuildKit, the default builder since Docker 23):
#
#   docker build -f deploy/Dockerfile -t acrnav:dev .
#
# linux/amd64 only: the torch and nvidia-cuda-* wheels that scripts/setup.sh installs are x86_64.

# Base images pinned by digest, so a rebuild gets the same bases as the last one (a tag moves
# with every upstream rebuild; a digest does not). The pins: rust:1.95-bookworm and
# debian:bookworm-slim as multi-arch index digests, taken from public Dockerfiles that pin the
# same tags (2026-12-17); this machine has no registry access to confirm them. To check or renew:
#   docker buildx imagetools inspect rust:1.95-bookworm --format '{{json .Manifest.Digest}}'
#   docker buildx imagetools inspect debian:bookworm-slim --format '{{json .Manifest.Digest}}'
# and override without editing: docker build --build-arg RUST_IMAGE=rust:1.95-bookworm@sha256:...
# scripts/validate-deploy.sh fails on a FROM or *_IMAGE default without a digest.
ARG RUST_IMAGE=rust:1.95-bookworm@sha256:6258907abe69656e41cd992e0b705cdcfabcbbe3db374f92ed2d47121282d4a1
ARG RUNTIME_IMAGE=debian:bookworm-slim@sha256:abd67ffcfa541b485a3dff59865ab629aa048a6c613e639d36e7456b0b229241

# --- builder -------------------------------------------------------------------------------------
FROM ${RUST_IMAGE} AS builder
SHELL ["/bin/bash", "-o", "pipefail", "-c"]

# protoc for the gRPC crates, pip for the torch wheel (scripts/setup.sh skips what is present).
# The base image pins the Debian release; the packages follow its security updates.
# hadolint ignore=DL3008
RUN apt-get update \
 && apt-get install -y --no-install-recommends protobuf-compiler python3-pip \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /src

# libtorch 2.13.0 from the PyPI wheel into /src/.deps, exactly as on a developer machine. Only the
# script is copied first, so this (large) layer is reused until setup.sh changes. (pip installs
# with --target, which Debian's externally-managed check already skips; the variable makes sure.)
COPY scripts/setup.sh scripts/setup.sh
RUN PIP_BREAK_SYSTEM_PACKAGES=1 ./scripts/setup.sh

COPY . .

# .cargo/config.toml points LIBTORCH at /src/.deps/libtorch. The binaries get an absolute rpath to
# /src/.deps/torch-2.13.0/torch/lib (build-support/); the runtime stage sets LD_LIBRARY_PATH instead.
# Then /out collects the binaries and the shared libraries they load from the wheel (libtorch_cpu,
# libc10, libgomp and the CUDA runtime/CUPTI that libtorch_cpu links), found with ldd and kept in
# the wheel's relative layout (torch/lib, nvidia/cu13/lib) so that libtorch_cpu's own RPATH
# ($ORIGIN/../../nvidia/cu13/lib) still resolves.
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/usr/local/cargo/git \
    --mount=type=cache,target=/src/target \
    set -eux; \
    cargo build --release --locked \
      -p acrnav-replay-server -p acrnav-learner-service -p acrnav-actor-worker -p acrnav; \
    mkdir -p /out/bin /out/lib; \
    for b in replay-server learner actor-worker acrnav; do cp "target/release/$b" /out/bin/; done; \
    wheel="$(dirname "$(dirname "$(dirname "$(realpath .deps/libtorch/lib/libtorch_cpu.so)")")")"; \
    for lib in $(ldd /out/bin/* | awk -v w="$wheel" 'index($3, w "/") == 1 { print $3 }' | sort -u); do \
      real="$(realpath "$lib")"; rel="${real#"$wheel"/}"; \
      mkdir -p "/out/lib/$(dirname "$rel")"; cp "$real" "/out/lib/$rel"; \
    done; \
    find /out -type f

# --- runtime -------------------------------------------------------------------------------------
FROM ${RUNTIME_IMAGE} AS runtime
SHELL ["/bin/bash", "-o", "pipefail", "-c"]

# uid/gid 10001: the manifests run as this user (runAsNonRoot needs a numeric USER).
RUN groupadd --system --gid 10001 acrnav \
 && useradd --system --uid 10001 --gid 10001 --home-dir /home/acrnav --create-home \
      --shell /usr/sbin/nologin acrnav \
 && mkdir -p /etc/acrnav/token /etc/acrnav/tls /data \
 && chown 10001:10001 /data

COPY --from=builder /out/lib/ /opt/acrnav/lib/
COPY --from=builder /out/bin/ /usr/local/bin/
COPY scenarios/ /opt/acrnav/scenarios/
COPY configs/ /opt/acrnav/configs/

# The build's rpath (/src/.deps/...) does not exist here; libtorch is found through this path.
# libgomp spin-waits by default, which starves the other processes sharing the CPUs.
ENV LD_LIBRARY_PATH=/opt/acrnav/lib/torch/lib:/opt/acrnav/lib/nvidia/cu13/lib \
    OMP_WAIT_POLICY=PASSIVE \
    HOME=/home/acrnav

# Fail the build if a library is missing, and prove each binary loads.
RUN set -eux; \
    for b in replay-server learner actor-worker acrnav; do \
      if ldd "/usr/local/bin/$b" | grep 'not found'; then exit 1; fi; \
      "/usr/local/bin/$b" --help >/dev/null; \
    done

USER 10001:10001
WORKDIR /opt/acrnav
VOLUME ["/data"]
# No ENTRYPOINT: each Kubernetes container names its binary in `command`.
CMD ["acrnav", "--help"]
