#!/usr/bin/env bash
# The base images the Dockerfile and deploy/compose.yaml name, made on this
# machine because no container registry can be reached here (CI's machines
# are the same): Debian 12 by debootstrap from Debian's mirror, the Rust
# image from the machine's own toolchain, the NATS image from nats-server
# 2.10 (scripts/nats-server.sh). A user with a registry pulls the real
# images instead; the Dockerfile and compose.yaml are the same for both.
# Idempotent: an image that exists is kept (--force remakes them all).
set -euo pipefail
cd "$(dirname "$0")/../.."

force=false
[ "${1:-}" = --force ] && force=true
work=target/docker
mirror=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
mkdir -p "$work"

have() { ! $force && docker image inspect "$1" >/dev/null 2>&1; }

# debian:bookworm-slim: a minimal Debian 12 (the runtime stage's base).
if ! have debian:bookworm-slim; then
    rm -rf "$work/bookworm-slim"
    debootstrap --variant=minbase bookworm "$work/bookworm-slim" "$mirror" >"$work/debootstrap.log"
    # As in Debian's official images: no package lists, apt told not to keep debs.
    rm -rf "$work/bookworm-slim"/var/lib/apt/lists/* "$work/bookworm-slim"/var/cache/apt/*.bin
    tar -C "$work/bookworm-slim" -c . | docker import \
        --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
        --change 'CMD ["bash"]' - debian:bookworm-slim >/dev/null
    echo "base images: debian:bookworm-slim from debootstrap"
fi

# rust:1-bookworm: Debian 12 with a C/C++ compiler (meshoptimizer, zstd) and
# this machine's Rust toolchain, laid out as the official image lays it out.
if ! have rust:1-bookworm; then
    toolchain=$(rustc --print sysroot)
    docker rm -f caustic-base-rust >/dev/null 2>&1 || true
    # This machine's own certificate authorities (an egress proxy's, where
    # crates.io is reached through one) are trusted by cargo in the image.
    docker run --name caustic-base-rust -v /usr/local/share/ca-certificates:/host-ca:ro debian:bookworm-slim sh -ec '
        mkdir -p /usr/local/share/ca-certificates
        cp /host-ca/*.crt /usr/local/share/ca-certificates/ 2>/dev/null || true
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
            gcc g++ libc6-dev make pkg-config ca-certificates git >/dev/null
        rm -rf /var/lib/apt/lists/*
        mkdir -p /usr/local/rust /usr/local/cargo'
    # The toolchain without its documentation.
    tar -C "$toolchain" --exclude=./share/doc -c . | docker cp - caustic-base-rust:/usr/local/rust
    docker commit \
        --change 'ENV RUSTUP_HOME=/usr/local/rust CARGO_HOME=/usr/local/cargo' \
        --change 'ENV PATH=/usr/local/cargo/bin:/usr/local/rust/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
        --change 'CMD ["bash"]' \
        caustic-base-rust rust:1-bookworm >/dev/null
    docker rm caustic-base-rust >/dev/null
    echo "base images: rust:1-bookworm from $toolchain ($(rustc --version))"
fi

# nats:2.10-alpine (compose.yaml's name): the official release's static
# nats-server 2.10 on Debian, started as the official image starts it:
# arguments go to nats-server.
if ! have nats:2.10-alpine; then
    nats_server=$(./scripts/nats-server.sh)
    docker rm -f caustic-base-nats >/dev/null 2>&1 || true
    docker create --name caustic-base-nats debian:bookworm-slim >/dev/null
    docker cp "$nats_server" caustic-base-nats:/usr/local/bin/nats-server
    docker commit \
        --change 'ENTRYPOINT ["nats-server"]' --change 'CMD ["--jetstream"]' \
        --change 'EXPOSE 4222 6222 8222' \
        caustic-base-nats nats:2.10-alpine >/dev/null
    docker rm caustic-base-nats >/dev/null
    echo "base images: nats:2.10-alpine from $("$nats_server" --version)"
fi
