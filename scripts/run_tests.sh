#!/usr/bin/env bash
# Runs the test suite. DDS stays on loopback: where `unshare -n` works (root), the tests
# run in a fresh network namespace with only `lo` up; elsewhere they run as they are with
# ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST. Each run uses its own ROS_DOMAIN_ID.
set -euo pipefail
cd "$(dirname "$0")/.."
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 90) + 1 ))}"
export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:-$PWD/.venv}"
export MPLBACKEND=Agg
PYTEST=(.venv/bin/python -m pytest "$@")
if unshare -n true 2>/dev/null && command -v ip >/dev/null; then
  echo "run_tests: isolated network namespace (loopback only), ROS_DOMAIN_ID=$ROS_DOMAIN_ID"
  exec unshare -n bash -c 'ip link set lo up && exec "$@"' _ "${PYTEST[@]}"
else
  echo "run_tests: no network namespace available; DDS limited by ROS_AUTOMATIC_DISCOVERY_RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE, ROS_DOMAIN_ID=$ROS_DOMAIN_ID"
  exec "${PYTEST[@]}"
fi
