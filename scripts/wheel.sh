#!/usr/bin/env bash
# The portable wheel (called by scripts/dev.sh wheel and scripts/dev.sh wheel-test).
#
#   scripts/wheel.sh build   build dist/gsvloc-*-manylinux_*.whl
#   scripts/wheel.sh test    check that wheel in a clean room (scripts/wheel_cleanroom.sh)
#
# The development build links Debian's shared Ceres, OpenCV and GeographicLib.
# A wheel cannot rely on them, so this script builds the three from Debian's
# source tarballs (SHA-256 pinned) as static, position-independent libraries:
#   - OpenCV 4.6.0 with only core, imgproc, features2d, calib3d and flann, no
#     GUI, codecs, OpenCL, IPP, LAPACK or TBB (so no X11, GL or GPL code);
#   - Ceres 2.1.0 with miniglog, Eigen's sparse back end and no SuiteSparse,
#     CXSparse, LAPACK, gflags or glog (so no GPL code);
#   - GeographicLib 2.1.2.
# They are cached in $GSVLOC_WHEEL_CACHE (default ~/.cache/gsvloc-wheel), keyed
# by version and build flags, so later wheels only rebuild gsvloc itself.
# The extension links them, libstdc++ and libgcc statically and keeps their
# symbols private; auditwheel then bundles libgomp and tags the wheel.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="${GSVLOC_WHEEL_PYTHON:-$ROOT/.venv/bin/python}"
CACHE="${GSVLOC_WHEEL_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/gsvloc-wheel}"
DIST="$ROOT/dist"
JOBS="$(nproc)"
MAX_WHEEL_MB=20
# FLANN's headers: as scripts/dev.sh found them (the system's, or unpacked into .deps/).
export GSVLOC_FLANN_INCLUDE_DIR="${GSVLOC_FLANN_INCLUDE_DIR:-$ROOT/.deps/flann/usr/include}"
[ -f "$GSVLOC_FLANN_INCLUDE_DIR/flann/config.h" ] || GSVLOC_FLANN_INCLUDE_DIR=/usr/include

say() { printf '[wheel] %s\n' "$*" >&2; }
die() { say "error: $*"; exit 1; }

DEBIAN_POOL=http://deb.debian.org/debian/pool/main
OPENCV_TARBALL=opencv_4.6.0+dfsg.orig.tar.xz
OPENCV_SHA256=40a59ba7e5c18a43652de0a08733c9843a39bba619b1f3e26a5fac4a6f041423
CERES_TARBALL=ceres-solver_2.1.0+really2.1.0+dfsg.orig.tar.xz
CERES_SHA256=acd5774187a8ea92bdf9e6d1faeb22c00bf30b1ad226ef6e2ade8b7636bbc336
GEOGRAPHICLIB_TARBALL=geographiclib_2.1.2.orig.tar.gz
GEOGRAPHICLIB_SHA256=b062b472dae3d371b3005f4ea2fc59af687b8ea76eb23df732ec11c500fba959

COMMON_CMAKE=(
  -G Ninja -DCMAKE_BUILD_TYPE=Release -DBUILD_SHARED_LIBS=OFF
  -DCMAKE_POSITION_INDEPENDENT_CODE=ON -DCMAKE_INSTALL_LIBDIR=lib
  "-DCMAKE_CXX_FLAGS=-fvisibility=hidden -fvisibility-inlines-hidden"
  "-DCMAKE_C_FLAGS=-fvisibility=hidden"
)
OPENCV_CMAKE=(
  -DBUILD_LIST=core,imgproc,features2d,calib3d,flann
  # The same instruction-set baseline as Debian's build (run-time dispatch above it).
  -DCPU_BASELINE=SSE2 -DCPU_BASELINE_DISABLE=SSE3
  -DWITH_IPP=OFF -DWITH_ITT=OFF -DWITH_OPENCL=OFF -DWITH_LAPACK=OFF -DWITH_EIGEN=ON
  -DWITH_TBB=OFF -DWITH_OPENMP=OFF -DWITH_PTHREADS_PF=ON -DWITH_CAROTENE=OFF
  -DWITH_ADE=OFF -DWITH_PROTOBUF=OFF -DWITH_QUIRC=OFF -DWITH_VA=OFF -DWITH_VA_INTEL=OFF
  -DWITH_GTK=OFF -DWITH_QT=OFF -DWITH_OPENGL=OFF -DWITH_VTK=OFF -DWITH_CUDA=OFF
  -DWITH_FFMPEG=OFF -DWITH_GSTREAMER=OFF -DWITH_V4L=OFF -DWITH_1394=OFF
  -DWITH_JPEG=OFF -DWITH_PNG=OFF -DWITH_TIFF=OFF -DWITH_WEBP=OFF -DWITH_OPENJPEG=OFF
  -DWITH_JASPER=OFF -DWITH_OPENEXR=OFF -DWITH_GDAL=OFF -DWITH_GDCM=OFF -DWITH_VULKAN=OFF
  -DBUILD_ZLIB=OFF -DZLIB_LIBRARY=/usr/lib/x86_64-linux-gnu/libz.a -DZLIB_INCLUDE_DIR=/usr/include
  -DBUILD_TESTS=OFF -DBUILD_PERF_TESTS=OFF -DBUILD_EXAMPLES=OFF -DBUILD_DOCS=OFF
  -DBUILD_opencv_apps=OFF -DBUILD_JAVA=OFF -DBUILD_opencv_python2=OFF -DBUILD_opencv_python3=OFF
  -DOPENCV_GENERATE_PKGCONFIG=OFF -DBUILD_INFO_SKIP_TIMESTAMP=ON -DCV_TRACE=OFF
)
CERES_CMAKE=(
  # miniglog logs fatal errors only. Ceres' errors reach gsvloc as failed solves
  # and covariances, which its results report; logging them would also print
  # messages the development build does not (Eigen's sparse QR calls a rank-
  # deficient Jacobian, which gsvloc then regularises, an error; SuiteSparse's
  # a warning).
  -DMINIGLOG=ON -DMINIGLOG_MAX_LOG_LEVEL=-3 -DGFLAGS=OFF
  -DSUITESPARSE=OFF -DCXSPARSE=OFF -DLAPACK=OFF -DCUDA=OFF -DEIGENSPARSE=ON
  -DBUILD_TESTING=OFF -DBUILD_EXAMPLES=OFF -DBUILD_BENCHMARKS=OFF -DPROVIDE_UNINSTALL_TARGET=OFF
  # Any Eigen header that is not MPL-2.0 stops the build.
  "-DCMAKE_CXX_FLAGS=-fvisibility=hidden -fvisibility-inlines-hidden -DEIGEN_MPL2_ONLY"
)
GEOGRAPHICLIB_CMAKE=(
  -DBUILD_DOCUMENTATION=OFF -DBUILD_MANPAGES=OFF -DBUILD_BOTH_LIBS=OFF
)

# The cache key of one library: its tarball's hash and its flags.
cache_key() {
  local sha="$1"; shift
  printf '%s\n' "$sha" "${COMMON_CMAKE[@]}" "$@" "$(c++ --version | head -1)" | sha256sum | cut -c1-12
}

fetch() {  # fetch TARBALL SHA256 POOL_DIR -> path of the verified tarball
  local name="$1" sha="$2" dir="$3" dest="$CACHE/downloads/$1"
  mkdir -p "$CACHE/downloads"
  if [ ! -f "$dest" ] || ! echo "$sha  $dest" | sha256sum -c --status; then
    say "downloading $name"
    "$PY" -c 'import sys, urllib.request; urllib.request.urlretrieve(sys.argv[1], sys.argv[2])' \
      "$DEBIAN_POOL/$dir/${name//+/%2b}" "$dest.part"
    echo "$sha  $dest.part" | sha256sum -c --status || die "$name: SHA-256 mismatch"
    mv "$dest.part" "$dest"
  fi
  printf '%s' "$dest"
}

# build_dep NAME TARBALL SHA256 POOL_DIR CMAKE_ARGS... -> prints the install prefix
build_dep() {
  local name="$1" tarball="$2" sha="$3" dir="$4"; shift 4
  local prefix="$CACHE/$name-$(cache_key "$sha" "$@")"
  if [ -f "$prefix/.complete" ]; then
    say "$name: cached in $prefix"
    printf '%s' "$prefix"
    return
  fi
  local archive work start=$SECONDS
  archive="$(fetch "$tarball" "$sha" "$dir")"
  work="$(mktemp -d "$CACHE/work-$name.XXXXXX")"
  say "$name: building into $prefix (one-off; cached afterwards)"
  tar -xf "$archive" -C "$work"
  local src
  src="$(find "$work" -mindepth 1 -maxdepth 1 -type d | head -1)"
  rm -rf "$prefix"
  cmake -S "$src" -B "$work/build" "${COMMON_CMAKE[@]}" "-DCMAKE_INSTALL_PREFIX=$prefix" "$@" \
    > "$work/configure.log" 2>&1 || { tail -40 "$work/configure.log" >&2; die "$name: configure failed"; }
  cmake --build "$work/build" -j "$JOBS" > "$work/build.log" 2>&1 \
    || { tail -40 "$work/build.log" >&2; die "$name: build failed"; }
  cmake --install "$work/build" > /dev/null
  mkdir -p "$prefix/share/licenses"
  for f in LICENSE LICENSE.txt COPYRIGHT; do
    [ -f "$src/$f" ] && cp "$src/$f" "$prefix/share/licenses/"
  done
  touch "$prefix/.complete"
  rm -rf "$work"
  # Builds of this library with other flags or sources are stale now.
  find "$CACHE" -mindepth 1 -maxdepth 1 -name "$name-*" ! -name "$(basename "$prefix")" -exec rm -rf {} +
  say "$name: built in $((SECONDS - start)) s"
  printf '%s' "$prefix"
}

build_deps() {
  OPENCV_PREFIX="$(build_dep opencv "$OPENCV_TARBALL" "$OPENCV_SHA256" o/opencv "${OPENCV_CMAKE[@]}")"
  CERES_PREFIX="$(build_dep ceres "$CERES_TARBALL" "$CERES_SHA256" c/ceres-solver "${CERES_CMAKE[@]}")"
  GEOGRAPHICLIB_PREFIX="$(build_dep geographiclib "$GEOGRAPHICLIB_TARBALL" "$GEOGRAPHICLIB_SHA256" \
    g/geographiclib "${GEOGRAPHICLIB_CMAKE[@]}")"
}

# The licence texts of everything compiled into the wheel, into DIR.
collect_licenses() {
  local dir="$1" pybind11_license
  mkdir -p "$dir"
  cp "$OPENCV_PREFIX/share/licenses/LICENSE" "$dir/OpenCV-Apache-2.0.txt"
  local f
  for f in "$OPENCV_PREFIX"/share/licenses/opencv4/*; do  # code OpenCV's core carries (Berkeley SoftFloat)
    cp "$f" "$dir/OpenCV-$(basename "$f")"
  done
  cp "$CERES_PREFIX/share/licenses/LICENSE" "$dir/Ceres-Solver-BSD-3-Clause.txt"
  cp "$GEOGRAPHICLIB_PREFIX/share/licenses/LICENSE.txt" "$dir/GeographicLib-MIT.txt"
  cp /usr/share/common-licenses/MPL-2.0 "$dir/Eigen-MPL-2.0.txt"
  cp "$GSVLOC_FLANN_INCLUDE_DIR/../share/doc/libflann-dev/copyright" "$dir/FLANN-BSD-3-Clause.txt"
  cp /usr/share/doc/liblz4-1/copyright "$dir/LZ4-BSD-2-Clause.txt"
  cp /usr/share/doc/zlib1g/copyright "$dir/zlib-Zlib.txt"
  pybind11_license="$("$PY" -c '
from importlib.metadata import distribution
files = [f for f in distribution("pybind11").files or [] if f.name == "LICENSE"]
print(files[0].locate() if files else "")')"
  [ -f "$pybind11_license" ] || die "pybind11's LICENSE not found in its distribution"
  cp "$pybind11_license" "$dir/pybind11-BSD-3-Clause.txt"
  # libstdc++ and libgcc (linked in) and libgomp (bundled): GPL-3.0 with the
  # GCC Runtime Library Exception, which allows shipping them in any program.
  cp /usr/share/doc/gcc-12-base/copyright "$dir/GCC-runtime-GPL-3.0-with-GCC-exception-3.1.txt"
  cp /usr/share/common-licenses/GPL-3 "$dir/GCC-runtime-GPL-3.0.txt"
}

build_wheel() {
  build_deps
  local start=$SECONDS work raw wheel
  "$PY" -m pip install -q --disable-pip-version-check "auditwheel>=6" "patchelf>=0.17" "wheel>=0.40"
  work="$(mktemp -d)"
  trap 'rm -rf "$work"' RETURN
  say "building the gsvloc extension against the static libraries"
  CMAKE_PREFIX_PATH="$OPENCV_PREFIX:$CERES_PREFIX" \
  PKG_CONFIG_PATH="$GEOGRAPHICLIB_PREFIX/lib/pkgconfig" \
    "$PY" -m pip wheel "$ROOT" --no-deps --no-build-isolation --disable-pip-version-check -q \
      -w "$work/raw" "-Cbuild-dir=$CACHE/build-gsvloc" \
      -Ccmake.define.GSVLOC_PORTABLE=ON \
      "-Ccmake.define.OpenCV_DIR=$OPENCV_PREFIX/lib/cmake/opencv4" \
      "-Ccmake.define.Ceres_DIR=$CERES_PREFIX/lib/cmake/Ceres"
  raw="$(ls "$work"/raw/gsvloc-*.whl)"
  say "auditwheel: bundling the remaining shared libraries and choosing the manylinux tag"
  PATH="$(dirname "$PY"):$PATH" "$PY" -m auditwheel repair --only-plat -w "$work/repaired" "$raw" > "$work/auditwheel.log" 2>&1 \
    || { cat "$work/auditwheel.log" >&2; die "auditwheel repair failed"; }
  wheel="$(ls "$work"/repaired/gsvloc-*.whl)"
  # The licence texts go into the wheel's .dist-info/licenses.
  "$PY" -m wheel unpack -d "$work/unpacked" "$wheel" > /dev/null
  local tree
  tree="$(ls -d "$work"/unpacked/gsvloc-*)"
  collect_licenses "$(ls -d "$tree"/gsvloc-*.dist-info)/licenses/third_party"
  mkdir -p "$DIST"
  rm -f "$DIST"/gsvloc-*-manylinux_*.whl
  "$PY" -m wheel pack -d "$DIST" "$tree" > /dev/null
  wheel="$DIST/$(basename "$wheel")"
  check_wheel "$wheel"
  say "built $wheel ($(du -h "$wheel" | cut -f1)) in $((SECONDS - start)) s"
}

# The wheel needs only glibc and what it bundles, and stays within its size.
check_wheel() {
  local wheel="$1" size_mb
  size_mb=$(( $(stat -c %s "$wheel") / 1000000 ))
  [ "$size_mb" -le "$MAX_WHEEL_MB" ] || die "$wheel is $size_mb MB (limit $MAX_WHEEL_MB MB)"
  "$PY" - "$wheel" <<'PYEOF'
import re, subprocess, sys, tempfile, zipfile
from pathlib import Path
wheel = sys.argv[1]
glibc = re.compile(r"^(libc|libm|libdl|librt|libpthread|ld-linux-x86-64)\.so\.\d+$")
with tempfile.TemporaryDirectory() as tmp:
    zipfile.ZipFile(wheel).extractall(tmp)
    objects = sorted(p for p in Path(tmp).rglob("*.so*") if p.is_file())
    bundled = {p.name for p in objects}
    bad = []
    for obj in objects:
        dynamic = subprocess.run(["readelf", "-d", str(obj)], capture_output=True, text=True, check=True).stdout
        for name in re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", dynamic):
            if not glibc.match(name) and name not in bundled:
                bad.append(f"{obj.name} needs {name}")
        if re.search(r"libX11|libGL|libxcb", dynamic):
            bad.append(f"{obj.name} links X11 or GL")
    licenses = [n for n in zipfile.ZipFile(wheel).namelist() if "/licenses/third_party/" in n]
    if not licenses:
        bad.append("no third-party licence texts in .dist-info/licenses")
    if bad:
        sys.exit("wheel check failed:\n  " + "\n  ".join(bad))
    print("[wheel] bundled: " + ", ".join(sorted(bundled)), file=sys.stderr)
    print(f"[wheel] {len(licenses)} licence texts", file=sys.stderr)
PYEOF
}

case "${1:-build}" in
  deps) build_deps ;;
  build) build_wheel ;;
  test) build_wheel; exec "$ROOT/scripts/wheel_cleanroom.sh" "$(ls -t "$DIST"/gsvloc-*manylinux*.whl | head -1)" ;;
  *) die "usage: scripts/wheel.sh [deps|build|test]" ;;
esac
