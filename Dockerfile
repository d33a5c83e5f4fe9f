# syntax=docker/dockerfile:1
#
# himap serve: multi-stage build.
#   build    Rust toolchain + libtorch (the PyTorch 2.15.0 wheel, as scripts/setup.sh
#            installs it: no Python deps, only the two CUDA runtime libraries that
#            libtorch_cpu links), the release binary, and the shipped model.
#   runtime  Debian slim with only the shared libraries the binary loads, a
#            non-root user, the model, the config and a health check.
#
#   docker build -t himap .
#   docker run -p 8080:8080 -p 50051:50051 himap
#
# The image carries the shipped model (models/himap-default.safetensors, the
# server's default model.path); mount another over it or set HIMAP_MODEL__PATH.
# Extra (fine-tuned) models: mount a folder and set HIMAP_MODELS__DIR to it, as
# deploy/compose and deploy/k8s do with /models.

ARG RUST_VERSION=1.95
ARG TORCH_VERSION=2.15.0
ARG CUDA_RT_VERSION=13.2.86

FROM rust:${RUST_VERSION}-bookworm AS build
ARG TORCH_VERSION
ARG CUDA_RT_VERSION
# python3-venv only to unpack the libtorch wheel.
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3-venv \
 && rm -rf /var/lib/apt/lists/*
RUN python3 -m venv /opt/venv \
 && /opt/venv/bin/pip install --no-cache-dir --no-deps \
      "torch==${TORCH_VERSION}" "nvidia-cuda-runtime==${CUDA_RT_VERSION}" "nvidia-cuda-cupti==${CUDA_RT_VERSION}"
ENV LIBTORCH=/opt/venv/lib/python3.11/site-packages/torch
WORKDIR /src
COPY Cargo.toml Cargo.lock build.rs ./
# build.rs generates the gRPC code from the proto (protox: no protoc needed).
COPY proto ./proto
COPY src ./src
COPY benches ./benches
COPY config ./config
COPY models ./models
RUN cargo build --release --locked --bin himap \
 && mkdir -p /out/models \
 && cp models/himap-default.safetensors /out/models/
# The libraries the binary loads, in the wheel's layout (libtorch_cpu finds the
# CUDA runtime through its RUNPATH, $ORIGIN/../../nvidia/cu13/lib).
RUN set -eux; site=/opt/venv/lib/python3.11/site-packages; \
    mkdir -p /out/torch/torch/lib /out/torch/nvidia/cu13/lib; \
    cp -L "$site"/torch/lib/libtorch_cpu.so "$site"/torch/lib/libc10.so "$site"/torch/lib/libgomp.so.1 /out/torch/torch/lib/; \
    cp -L "$site"/nvidia/cu13/lib/libcupti.so.13 "$site"/nvidia/cu13/lib/libcudart.so.13 /out/torch/nvidia/cu13/lib/

FROM debian:bookworm-slim AS runtime
# curl for the health check only.
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates curl \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --system --uid 10001 --home-dir /srv/himap --shell /usr/sbin/nologin himap \
 && install -d -o 10001 -g 10001 /var/lib/himap
COPY --from=build /out/torch /opt/libtorch
ENV LD_LIBRARY_PATH=/opt/libtorch/torch/lib
COPY --from=build /src/target/release/himap /usr/local/bin/himap
WORKDIR /srv/himap
COPY --from=build --chown=himap:himap /out/models ./models
COPY --chown=himap:himap config ./config
USER 10001:10001
# Other machines can reach these addresses, so the server starts only with
# HIMAP_SERVER__AUTH_TOKEN set, or HIMAP_SERVER__AUTH=none said on purpose.
ENV HIMAP_SERVER__LISTEN=0.0.0.0:8080 \
    HIMAP_SERVER__OPS_LISTEN=0.0.0.0:9090 \
    HIMAP_SERVER__GRPC_LISTEN=0.0.0.0:50051 \
    HIMAP_LOG__FORMAT=json \
    HIMAP_SESSIONS__DATA_DIR=/var/lib/himap
# The embedded session store: a container restarted on this volume takes its
# sessions up again.
VOLUME /var/lib/himap
EXPOSE 8080 9090 50051
HEALTHCHECK --interval=15s --timeout=3s --start-period=30s --retries=3 \
  CMD ["curl", "-fsS", "http://127.0.0.1:9090/readyz"]
STOPSIGNAL SIGTERM
ENTRYPOINT ["himap"]
CMD ["serve", "--config", "config/default.toml"]
