# caustic on software Vulkan (Mesa lavapipe): runs anywhere, no GPU needed.
# With a GPU, run with the NVIDIA container toolkit and its Vulkan ICD.
FROM rust:1-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked && strip target/release/caustic

FROM debian:bookworm-slim
RUN apt-get update \
    && apt-get install -y --no-install-recommends mesa-vulkan-drivers libvulkan1 ca-certificates \
    && rm -rf /var/lib/apt/lists/*
COPY --from=build /src/target/release/caustic /usr/local/bin/caustic
WORKDIR /work
ENTRYPOINT ["caustic"]
CMD ["render", "-o", "/work/out.png"]
