# caustic's render server. Runs on software Vulkan (Mesa lavapipe) anywhere;
# with the NVIDIA container toolkit it uses the GPU's Vulkan driver.
# CI builds it as it is (scripts/docker/build.sh) and runs it (tests/container).
FROM rust:1-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked && strip target/release/caustic

FROM debian:bookworm-slim
# lavapipe from Mesa 25 (bookworm-backports): with its shaders compiled it
# renders 2.4-4.9x faster than bookworm's Mesa 22 (docs/benchmarks.md, "Mesa
# versions of lavapipe"); it compiles them at their first dispatch, so its
# shader cache lives on the data volume and is warmed below.
RUN echo "deb http://deb.debian.org/debian bookworm-backports main" > /etc/apt/sources.list.d/backports.list \
    && apt-get update \
    && apt-get install -y --no-install-recommends -t bookworm-backports mesa-vulkan-drivers \
    && apt-get install -y --no-install-recommends libvulkan1 ca-certificates \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --create-home --home-dir /var/lib/caustic caustic
COPY --from=build /src/target/release/caustic /usr/local/bin/caustic
# "graphics" makes the NVIDIA toolkit mount its Vulkan ICD; without it caustic
# silently gets lavapipe (it logs which adapter it picked).
ENV CAUSTIC_ADDR=0.0.0.0:8080 \
    CAUSTIC_DATA_DIR=/var/lib/caustic/data \
    MESA_SHADER_CACHE_DIR=/var/lib/caustic/data/mesa-shader-cache \
    NVIDIA_VISIBLE_DEVICES=all \
    NVIDIA_DRIVER_CAPABILITIES=compute,graphics,utility
USER caustic
# The default scene's kernels and the denoiser its checkpoints run, compiled
# into the cache a new volume starts with (tests/container checks that its
# first job compiles nothing).
RUN mkdir -p /var/lib/caustic/data \
    && for integrator in megakernel wavefront; do \
        caustic --adapter cpu render --width 16 --height 16 --spp 1 --integrator $integrator --denoise atrous -o /tmp/warm.png; \
    done \
    && rm /tmp/warm.png
VOLUME /var/lib/caustic/data
EXPOSE 8080
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s CMD ["caustic", "healthcheck"]
ENTRYPOINT ["caustic"]
CMD ["serve"]
