#!/bin/bash
# Stages the comparison with Mitsuba 3 on the GPU (scripts/mitsuba-compare.py,
# docs/benchmarks.md "caustic beside Mitsuba 3"): the device's Python is
# 3.12 and has numpy; mitsuba 3.9.1 and drjit 1.5.0 travel as wheels in
# .whl/ (ignored through .git/info/exclude), the mitsuba wheel cut to its
# cuda_ad_rgb variant so that it fits the tool's 64 MiB with the binary
# (scripts/device/stage.sh). Then, on the device, with carry
# [".whl/a"] for a first call, `mkdir -p /tmp/wheelparts && cp
# .whl/a/mitsuba.part.aa /tmp/wheelparts/`, then on the still-warm machine
# [".gl", ".dev/device/caustic.gz", ".dev/device/assets/meshes", ".whl/b"]:
# `bash scripts/device/run-mitsuba.sh`.
set -euo pipefail
grep -qx '/.whl/' .git/info/exclude || echo /.whl/ >> .git/info/exclude
rm -rf .whl && mkdir -p .whl
python3 -m pip download --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
    --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 -d .whl mitsuba==3.9.1 drjit==1.5.0
wheel=$(ls .whl/mitsuba-*.whl)
work=$(mktemp -d)
(cd "$work" && unzip -q "$OLDPWD/$wheel" && find mitsuba -maxdepth 1 -name '*_ad_*.so' ! -name 'cuda_ad_rgb.*' -delete \
    && find mitsuba -maxdepth 1 -name 'scalar_*.so' -delete && rm "$OLDPWD/$wheel" && zip -q -r -9 "$OLDPWD/$wheel" .)
rm -rf "$work"
# Two parts: each device call's tree (about 25 MiB) leaves room for one.
mkdir -p .whl/a .whl/b
split -b 31M "$wheel" .whl/mitsuba.part.
mv .whl/mitsuba.part.aa .whl/a/ && mv .whl/mitsuba.part.ab .whl/b/ && mv .whl/drjit-*.whl .whl/b/
rm "$wheel"
du -sh .whl/a .whl/b .dev/device/caustic.gz
