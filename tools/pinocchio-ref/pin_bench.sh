#!/usr/bin/env bash
# Runs pin_bench on a URDF, building it first when missing (into $PBT_PIN_BUILD_DIR, by default
# target/pinocchio-ref). Benchmarks call this so they never duplicate the build logic.
#   tools/pinocchio-ref/pin_bench.sh URDF [iterations] [seed]
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
build="${PBT_PIN_BUILD_DIR:-$here/../../target/pinocchio-ref}"
if [ ! -x "$build/pin_bench" ]; then
  echo "pin_bench.sh: building pin_bench into $build (about 80 s, once)" >&2
  "$here/build.sh" "$build" >&2 2>"$build.log" || { cat "$build.log" >&2; exit 1; }
fi
exec "$build/pin_bench" "$@"
