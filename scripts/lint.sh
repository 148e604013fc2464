#!/usr/bin/env bash
# The checks CI runs before the tests: formatting, clippy on every target with warnings as
# errors, the documentation with warnings as errors (broken intra-doc links), and every
# benchmark compiled (benches must build even though CI does not time them).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo fmt --check
cargo clippy --all-targets -- -D warnings
RUSTDOCFLAGS="-D warnings" cargo doc --no-deps
cargo bench --no-run
