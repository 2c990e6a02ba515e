# caustic's render server. Runs on software Vulkan (Mesa lavapipe) anywhere;
# with the NVIDIA container toolkit it uses the GPU's Vulkan driver.
# scripts/container-smoke.sh mirrors these steps natively in CI: keep them in step.
FROM rust:1-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked && strip target/release/caustic

FROM debian:bookworm-slim
RUN apt-get update \
    && apt-get install -y --no-install-recommends mesa-vulkan-drivers libvulkan1 ca-certificates \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --create-home --home-dir /var/lib/caustic caustic
COPY --from=build /src/target/release/caustic /usr/local/bin/caustic
# "graphics" makes the NVIDIA toolkit mount its Vulkan ICD; without it caustic
# silently gets lavapipe (it logs which adapter it picked).
ENV CAUSTIC_ADDR=0.0.0.0:8080 \
    CAUSTIC_DATA_DIR=/var/lib/caustic/data \
    NVIDIA_VISIBLE_DEVICES=all \
    NVIDIA_DRIVER_CAPABILITIES=compute,graphics,utility
USER caustic
RUN mkdir -p /var/lib/caustic/data
VOLUME /var/lib/caustic/data
EXPOSE 8080
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s CMD ["caustic", "healthcheck"]
ENTRYPOINT ["caustic"]
CMD ["serve"]
