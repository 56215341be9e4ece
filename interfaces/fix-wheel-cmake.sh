#!/usr/bin/env bash
# SPDX-License-Identifier: Apache-2.0
# The ROS message wheels' exported CMake targets name the include directories of the
# interpreter they were built with (/opt/python/cp311-cp311/...), which CMake refuses as
# non-existent paths when a package generates interfaces against them. Point them at this
# venv's interpreter and numpy. Idempotent. Usage: fix-wheel-cmake.sh <venv>
set -euo pipefail
venv=$1
pyinc=$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
npinc=$("$venv/bin/python" -c 'import numpy; print(numpy.get_include())')
{ grep -rlI '/opt/python/cp311-cp311' "$venv/share" --include='*.cmake' || true; } | while read -r f; do
  sed -i -e "s#/opt/python/cp311-cp311/include/python3.11#$pyinc#g" \
    -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$npinc#g" "$f"
done
