#!/usr/bin/env bash
# Regenerate the shipped sample (videos/pool_run.avi, calib/pool_run.calib.toml and its ground
# truth fixtures/pool_run.truth.csv): 20 s of the paper's forward gait rendered by eeltrack.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --release --quiet
target/release/eeltrack render --gait forward --duration 20 --x0 0.6 --y0 0.5 --theta0 0.3 \
  --glare 8 --drop 4 --noise 1.5 --quality 40 --seed 7 \
  -o videos/pool_run.avi --calib calib/pool_run.calib.toml --truth fixtures/pool_run.truth.csv
