# deformd container image: the release binary on a slim Debian runtime.
#
#   docker build -f docker/Dockerfile -t deformd .        (from the repository root)
#   docker run -p 8080:8080 -v deformd-data:/data deformd
#
# The build steps are the ones .ci/run uses (`cargo build --release --locked
# --bin deformd`), so a green CI means this build compiles the same code with
# the same locked dependencies. Keep the two in step when either changes.
# (No Docker engine on the development machines: this file is not built in CI.)

# --- builder ------------------------------------------------------------------
FROM rust:1.95-slim-bookworm AS builder
WORKDIR /build

# Dependencies first, against placeholder sources, so this layer is reused
# until Cargo.toml or Cargo.lock change. Every target the manifest names must
# exist for cargo to read it, hence the placeholder benches.
COPY Cargo.toml Cargo.lock ./
RUN mkdir -p src benches \
 && echo 'fn main() {}' > src/main.rs \
 && touch src/lib.rs \
 && echo 'fn main() {}' > benches/engine.rs \
 && echo 'fn main() {}' > benches/http.rs \
 && cargo build --release --locked --bin deformd \
 && rm -rf src benches \
           target/release/deformd target/release/deps/deformd-* target/release/deps/libdeformd-* \
           target/release/.fingerprint/deformd-*

# The crate itself: sources, the contract and the embedded default config.
COPY src ./src
COPY benches ./benches
COPY proto ./proto
COPY config ./config
RUN cargo build --release --locked --bin deformd \
 && cp target/release/deformd /usr/local/bin/deformd

# --- runtime ------------------------------------------------------------------
FROM debian:bookworm-slim

# ca-certificates for outbound TLS should a deployment need it; curl for HEALTHCHECK.
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates curl \
 && rm -rf /var/lib/apt/lists/*

RUN groupadd --system --gid 10001 deformd \
 && useradd --system --uid 10001 --gid deformd --home-dir /data --no-create-home \
            --shell /usr/sbin/nologin deformd \
 && mkdir -p /data \
 && chown deformd:deformd /data

COPY --from=builder /usr/local/bin/deformd /usr/local/bin/deformd

# Configuration is by environment (DEFORMD_* overrides every key of
# config/default.toml, e.g. DEFORMD_AUTH_TOKENS, DEFORMD_SESSIONS__TTL), or
# mount a file and pass `--config FILE`.
ENV DEFORMD_BIND=0.0.0.0:8080 \
    DEFORMD_DATA_DIR=/data \
    DEFORMD_LOG_FORMAT=json

# The embedded store (uploaded templates, session records).
VOLUME /data
WORKDIR /data
EXPOSE 8080

HEALTHCHECK --interval=15s --timeout=3s --start-period=10s --retries=3 \
  CMD curl -fsS http://127.0.0.1:8080/health || exit 1

# SIGTERM (docker stop) drains in-flight requests and exits 0.
STOPSIGNAL SIGTERM
USER deformd
ENTRYPOINT ["/usr/local/bin/deformd"]
