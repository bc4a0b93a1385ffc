# The simulated bench as a service: `shaftcal sim serve` in a container (docs/simulator.md §8).
#
#   docker build -f sim/Dockerfile -t shaftcal-sim .        (build context: the repository root)
#   docker run --rm -p 5000:5000 -p 5001:5001 -v "$PWD/sim-run:/run/shaftcal-sim" shaftcal-sim
#
# Only the paths the build needs are copied, so no .dockerignore is used. tests/container_recipe.rs
# parses this file and runs the binary with its ENTRYPOINT and CMD; CI does not build the image.

# ---- build: the workspace's rust-version (Cargo.toml, [workspace.package]) ----
FROM rust:1.89-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY src ./src
COPY sim ./sim
# [[bench]] targets are declared in Cargo.toml, so their files must exist even for `--bin`.
COPY benches ./benches
# Embedded at compile time by `sqlx::migrate!()` (src/results/db.rs).
COPY migrations ./migrations
RUN cargo build --release --locked --bin shaftcal

# ---- runtime ----
FROM debian:bookworm-slim AS runtime
# socat: the HEALTHCHECK's client for the control socket. Nothing else is needed: the binary links
# only glibc, libm and libgcc_s. Not pinned: the base tag follows bookworm's point releases.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends socat \
    && rm -rf /var/lib/apt/lists/*
RUN useradd --system --uid 10001 --user-group --no-create-home --home-dir /var/lib/shaftcal-sim \
        --shell /usr/sbin/nologin shaftcal \
    && install -d -o shaftcal -g shaftcal -m 0755 /run/shaftcal-sim /var/lib/shaftcal-sim
COPY --from=build /src/target/release/shaftcal /usr/local/bin/shaftcal
COPY bench-configs/default.toml /etc/shaftcal/default.toml
USER 10001:10001
# Relative paths (e.g. `--record run.mcap`) land here; mount a volume to keep them.
WORKDIR /var/lib/shaftcal-sim
# The theodolites' TCP ports: 5000 + k for the k-th theodolite name in sorted order (T1, T2 in
# the default configuration).
EXPOSE 5000/tcp 5001/tcp
STOPSIGNAL SIGTERM
# Healthy = the control channel answers `status`. The check is a control command like any other:
# with `--record` it appears on /sim/control.
HEALTHCHECK --interval=30s --timeout=5s --start-period=10s --retries=3 \
    CMD ["sh", "-c", "printf '{\"id\":\"healthcheck\",\"cmd\":\"status\"}\\n' | socat -t 3 - UNIX-CONNECT:/run/shaftcal-sim/control.sock | grep -q '\"ok\":true'"]
ENTRYPOINT ["shaftcal", "sim", "serve"]
CMD ["/etc/shaftcal/default.toml", "--tcp", "0.0.0.0:5000", "--control-socket", "/run/shaftcal-sim/control.sock"]
