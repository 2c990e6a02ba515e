#!/usr/bin/env bash
# The image `caustic` from the repository's Dockerfile, as a user builds it
# (`docker build -t caustic .`), after scripts/docker/base-images.sh has made
# the base images this machine cannot pull. Prints the build time and the
# image's size (docs/deployment.md records them).
set -euo pipefail
cd "$(dirname "$0")/../.."
./scripts/docker/base-images.sh
start=$(date +%s)
docker build -t "${CAUSTIC_TEST_IMAGE:-caustic}" . >target/docker/build.log 2>&1 ||
    { tail -40 target/docker/build.log; echo "docker build failed (target/docker/build.log)"; exit 1; }
end=$(date +%s)
size=$(docker image inspect --format '{{.Size}}' "${CAUSTIC_TEST_IMAGE:-caustic}")
echo "docker build: $((end - start)) s, image $((size / 1000000)) MB"
