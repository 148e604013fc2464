#!/usr/bin/env bash
# Regenerate the shipped experiment (videos/experiment/: four short runs of different gaits,
# each an MPEG-4 video with its calibration and run description) and its truth
# (fixtures/experiment/: every frame's true pose, and hidden.toml, the effect switched on).
# Rendered by eeltrack with the pool conditions of real footage (--realistic: tiles and grout,
# moving caustics, the robot's shadow, motion blur, joint housings, a semi-transparent body,
# click noise on the calibration, re-encoded repeats for dropped frames), a few glare frames
# and dropped frames, and a water current the run descriptions do not mention.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --release --quiet
E=target/release/eeltrack
V=videos/experiment
T=fixtures/experiment
mkdir -p "$V" "$T"
# The hidden effect: keep it in step with fixtures/experiment/hidden.toml.
HIDDEN="current:V_x=0.015,V_y=-0.010"
render() { # stem gait duration x0 y0 theta0 seed glare drop
  "$E" render --gait "$2" --duration "$3" --x0 "$4" --y0 "$5" --theta0 "$6" --seed "$7" \
    --glare "$8" --drop "$9" --noise 1.5 --realistic --effect "$HIDDEN" \
    -o "$V/$1.mp4" --calib "$V/$1.calib.toml" --truth "$T/$1.truth.csv"
}
render forward       forward       10 0.8 0.8 0.3 21 2 2
render backward      backward      10 2.4 1.3 0.2 24 1 2
render circular      circular      12 1.4 1.3 0.0 22 2 1
render turn_in_place turn_in_place 10 1.6 0.9 1.0 23 1 2
