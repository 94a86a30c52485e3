#!/usr/bin/env bash
# Example CI step: verify the optimal plan of a task against every motor and task limit.
# Exit code: 0 all limits hold, 1 a limit is violated, 2 bad input, 3 infeasible or solver failure.
# The JUnit file shows one test case per constraint in any CI's test report.
set -euo pipefail
cd "$(dirname "$0")/.."
make install
.venv/bin/biorob-ocp check configs/pick_place.yaml --out out/ci --method optimal --method ruckig \
    --scenario nominal --junit out/ci/junit.xml
