#!/usr/bin/env bash
# The main job on the shipped sample: track videos/pool_run.avi with calib/pool_run.calib.toml
# into videos/pool_run.track.csv (+ .track.json and a QA overlay videos/pool_run.overlay.avi).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --release --quiet
target/release/eeltrack process --overlay videos/pool_run.overlay.avi "$@"
