# syntax=docker/dockerfile:1
# The navtwin image for batch engines (docs/batch.md): the release binary, the scenario files
# and their shared parameter file. Build from the repository root:
#   docker build -t registry.example.org/navtwin:0.1.0 .
# Run (the working directory holds scenarios/, so `navtwin run` finds scenarios/thesis.toml):
#   docker run --rm registry.example.org/navtwin:0.1.0 run --size ci

# ---- build: the same toolchain as rust-version in Cargo.toml, the same lock file ----
FROM rust:1.95-trixie AS build
WORKDIR /src
COPY . .
# The registry and target caches only speed up rebuilds on one builder; the binary is copied
# out of the cache mount because the mount is not part of the layer.
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked --bin navtwin \
    && install -D -m 0755 target/release/navtwin /out/usr/local/bin/navtwin \
    && mkdir -p /out/opt/navtwin/scenarios \
    && find scenarios -maxdepth 1 -name '*.toml' ! -name Cargo.toml \
         -exec cp {} /out/opt/navtwin/scenarios/ \;

# ---- runtime: glibc of the same Debian release, nothing else ----
FROM debian:trixie-slim
COPY --from=build /out/ /
RUN groupadd --system --gid 10001 navtwin \
    && useradd --system --uid 10001 --gid 10001 --home-dir /opt/navtwin \
         --shell /usr/sbin/nologin navtwin
USER 10001:10001
WORKDIR /opt/navtwin
ENTRYPOINT ["navtwin"]
CMD ["run"]
