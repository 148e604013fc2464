#!/usr/bin/env bash
# The main job on the shipped experiment (videos/experiment: four runs of the paper's gaits,
# each with its calibration and run description): install what is missing, build, then track
# every video, compare each with the paper's model, diagnose what the model is missing across
# the runs, and write one report. The last two lines are the verdict and the report's path.
# Outputs: videos/experiment/eeltrack-batch/ (tracks, comparisons, summary, diagnosis) and
# videos/experiment/eeltrack-batch/report/report.html. Extra arguments go to `eeltrack batch`
# (e.g. --force).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --release --quiet
out=videos/experiment/eeltrack-batch
target/release/eeltrack batch videos/experiment --out "$out" --report "$out/report" "$@"
