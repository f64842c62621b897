#!/usr/bin/env bash
# Build pin_bench (bench.cpp) against the Pinocchio that `pip install pin` brings.
#   tools/pinocchio-ref/build.sh [BUILD_DIR]     (default: tools/pinocchio-ref/build)
# Needs: pip install pin cmeel-eigen cmeel-urdfdom cmeel-urdfdom-headers ; g++ (C++17).
# PYTHON may name the interpreter whose site-packages hold them (default python3).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
out="${1:-$here/build}"
py="${PYTHON:-python3}"
cxx="${CXX:-g++}"

prefix="$("$py" -c 'import os, sysconfig; print(os.path.join(sysconfig.get_paths()["purelib"], "cmeel.prefix"))')"
for f in include/pinocchio/config.hpp include/eigen3/Eigen/Core \
         include/urdfdom_headers/urdf_model/model.h include/urdfdom/urdf_parser/urdf_parser.h \
         lib/libpinocchio_default.so lib/libpinocchio_parsers.so; do
  if [ ! -e "$prefix/$f" ]; then
    echo "build.sh: $prefix/$f missing; run: $py -m pip install pin cmeel-eigen cmeel-urdfdom cmeel-urdfdom-headers" >&2
    exit 1
  fi
done

mkdir -p "$out"
set -x
"$cxx" -std=c++17 -O3 -DNDEBUG \
  -DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS -DBOOST_MPL_LIMIT_LIST_SIZE=30 \
  -DBOOST_MPL_LIMIT_VECTOR_SIZE=30 -DBOOST_FUSION_INVOKE_MAX_ARITY=12 \
  -DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION -DPINOCCHIO_WITH_URDFDOM \
  -DPINOCCHIO_URDFDOM_HEADERS_MAJOR_VERSION=3 -DPINOCCHIO_URDFDOM_HEADERS_MINOR_VERSION=0 \
  -DPINOCCHIO_URDFDOM_HEADERS_PATCH_VERSION=0 \
  -I"$prefix/include" -I"$prefix/include/eigen3" \
  -I"$prefix/include/urdfdom" -I"$prefix/include/urdfdom_headers" \
  "$here/bench.cpp" -o "$out/pin_bench" \
  -L"$prefix/lib" -Wl,-rpath,"$prefix/lib" \
  -lpinocchio_default -lpinocchio_parsers -lboost_filesystem -lboost_serialization \
  -lconsole_bridge -lurdfdom_model
