#!/usr/bin/env bash
# Quick start #2: installs the dependencies, builds, runs every test suite.
# Real-data tests read ../shared/data (override with MOCAPDB_DATA) and fail
# loudly when it is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-debian.sh
bash scripts/build.sh -DMOCAPDB_WERROR=ON "$@"
ctest --test-dir "${BUILD_DIR:-build}" --output-on-failure
