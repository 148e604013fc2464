#!/usr/bin/env bash
# Install the system packages eeltrack builds against (and Debian's chromium, which the report
# test opens the HTML report in), when they are missing (Debian; as root).
set -euo pipefail
need=()
for p in libopencv-dev clang libclang-dev pkg-config chromium; do
  dpkg -s "$p" >/dev/null 2>&1 || need+=("$p")
done
if [ "${#need[@]}" -gt 0 ]; then
  echo "installing: ${need[*]}" >&2
  export DEBIAN_FRONTEND=noninteractive
  apt-get update
  apt-get install -y --no-install-recommends "${need[@]}"
fi
