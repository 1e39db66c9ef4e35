#!/usr/bin/env bash
# gsvloc developer entry point.
#
#   scripts/dev.sh          set up: system packages (when missing), .venv, editable build, C++ tests
#   scripts/dev.sh test     set up, then run every test: ctest (GoogleTest) and pytest
#   scripts/dev.sh demo     set up, then run the end-to-end demo (writes into gsvloc-demo/)
#   scripts/dev.sh bench    set up, then run the benchmarks and print their tables
#   scripts/dev.sh sanitize set up, then build the core, bindings and C++ tests with ASan and UBSan
#                           (in build-sanitize/) and run ctest and the binding tests (pytest -m bindings)
#   scripts/dev.sh wheel    set up, then build the portable wheel dist/gsvloc-*-manylinux_*.whl
#                           (static OpenCV, Ceres, GeographicLib built once into ~/.cache/gsvloc-wheel)
#   scripts/dev.sh wheel-test  build the wheel, then check it in a clean room (scripts/wheel_cleanroom.sh)
#
# Works on a bare Debian 12 machine with python3 and git (as root, or with sudo).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
VENV="$ROOT/.venv"
BUILD="$ROOT/build"
PY="$VENV/bin/python"
SHARED="$ROOT/../shared"

# Only the OpenCV modules the core links (not the libopencv-dev metapackage, which
# adds contrib, VTK and the rest), imgcodecs for the C++ tests, and no libflann-dev:
# FLANN's C++ API is header-only and that package would pull in boost, HDF5 and
# Open MPI, so its headers are unpacked from the Debian package (ensure_flann_headers).
APT_PACKAGES=(
  build-essential cmake ninja-build pkg-config git ca-certificates
  python3-venv python3-dev
  libeigen3-dev libceres-dev libgeographiclib-dev liblz4-dev zlib1g-dev
  libopencv-core-dev libopencv-imgproc-dev libopencv-features2d-dev libopencv-calib3d-dev
  libopencv-flann-dev libopencv-imgcodecs-dev
  libgtest-dev libbenchmark-dev
)
FLANN_DEB=libflann-dev
DEPS="$ROOT/.deps"

say() { printf '[dev.sh] %s\n' "$*" >&2; }
die() { say "error: $*"; exit 1; }

ensure_system_packages() {
  command -v dpkg-query >/dev/null || die "this script needs a Debian-based system (dpkg-query not found)"
  local missing=() pkg
  for pkg in "${APT_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
  done
  [ "${#missing[@]}" -eq 0 ] && return 0
  local sudo=()
  if [ "$(id -u)" -ne 0 ]; then
    command -v sudo >/dev/null || die "missing packages (${missing[*]}) and not root; install them or run as root"
    sudo=(sudo)
  fi
  say "installing system packages: ${missing[*]}"
  "${sudo[@]}" apt-get update
  DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y --no-install-recommends "${missing[@]}"
}

# FLANN's headers: the system's when libflann-dev is installed, else unpacked from
# Debian's libflann-dev package into .deps/ (nothing else of it is needed).
ensure_flann_headers() {
  if [ -f /usr/include/flann/config.h ]; then
    export GSVLOC_FLANN_INCLUDE_DIR=/usr/include
    return
  fi
  local dest="$DEPS/flann"
  if [ ! -f "$dest/usr/include/flann/config.h" ]; then
    say "unpacking FLANN's headers from Debian's $FLANN_DEB into $dest"
    local tmp
    tmp="$(mktemp -d)"
    if ! (cd "$tmp" && apt-get download "$FLANN_DEB" >/dev/null 2>&1); then
      local sudo=()
      [ "$(id -u)" -ne 0 ] && sudo=(sudo)
      "${sudo[@]}" apt-get update
      (cd "$tmp" && apt-get download "$FLANN_DEB") || die "apt-get download $FLANN_DEB failed"
    fi
    rm -rf "$dest"
    mkdir -p "$DEPS"
    dpkg-deb -x "$tmp"/"$FLANN_DEB"_*.deb "$dest.part" && mv "$dest.part" "$dest"
    rm -rf "$tmp"
  fi
  export GSVLOC_FLANN_INCLUDE_DIR="$dest/usr/include"
}

# Python dependencies are reinstalled only when pyproject.toml or this script change.
deps_stamp() { cat pyproject.toml scripts/dev.sh | sha256sum | cut -d' ' -f1; }

ensure_venv() {
  if [ ! -x "$PY" ]; then
    say "creating $VENV with $(command -v python3) ($(python3 --version))"
    python3 -m venv "$VENV"
  fi
  local stamp_file="$VENV/.gsvloc-deps" stamp
  stamp="$(deps_stamp)"
  local -a pip=("$PY" -m pip install --disable-pip-version-check -q)
  local -a build_flags=(
    --no-build-isolation
    "-Cbuild-dir=$BUILD"
    "-Ccmake.define.GSVLOC_BUILD_TESTS=ON"
    "-Ccmake.define.GSVLOC_BUILD_BENCH=ON"
    "-Ccmake.define.GSVLOC_FLANN_INCLUDE_DIR=$GSVLOC_FLANN_INCLUDE_DIR"
  )
  if [ "$(cat "$stamp_file" 2>/dev/null)" != "$stamp" ]; then
    say "installing Python build and test dependencies into $VENV"
    # setuptools 70.1+ builds the dependencies that come only as source (bdist_wheel
    # without the wheel package) when build isolation is off, as it is here.
    "${pip[@]}" --upgrade "pip>=23" "setuptools>=70.1"
    "${pip[@]}" "scikit-build-core>=0.10" "pybind11>=2.12"
    say "building gsvloc (C++ core, bindings, tests, benchmarks) in $BUILD"
    # The ray extra too: the tests run gsvloc batch on Ray (about 80 MB of wheels, 0.26 GB in the venv).
    "${pip[@]}" "${build_flags[@]}" -e ".[test,bench,ray]"
    # The fetch extra is streetlevel, which also requires pyequilib and so torch and
    # the CUDA wheels (about 5 GB) for its Look Around reprojection; gsvloc never
    # imports that part. The venv takes streetlevel and its other requirements only.
    local -a fetch
    mapfile -t fetch < <("$PY" - <<'PYEOF'
from importlib.metadata import requires
from packaging.requirements import Requirement
extra = [r for r in map(Requirement, requires("gsvloc")) if r.marker and r.marker.evaluate({"extra": "fetch"})]
print(*(f"{r.name}{r.specifier}" for r in extra), sep="\n")
PYEOF
)
    # Its wheel is read before anything is installed, so that pip never sees an
    # installed streetlevel without pyequilib (and says so as an error).
    local wheels
    wheels="$(mktemp -d)"
    "$PY" -m pip download -q --disable-pip-version-check --no-deps --only-binary :all: -d "$wheels" "${fetch[@]}"
    mapfile -t fetch < <("$PY" - "$wheels"/*.whl <<'PYEOF'
import sys, zipfile
from email.parser import Parser
from packaging.requirements import Requirement
for wheel in sys.argv[1:]:
    with zipfile.ZipFile(wheel) as archive:
        name = next(n for n in archive.namelist() if n.endswith(".dist-info/METADATA"))
        metadata = Parser().parsestr(archive.read(name).decode())
    for text in metadata.get_all("Requires-Dist") or []:
        r = Requirement(text)
        if r.name.lower() != "pyequilib" and (r.marker is None or r.marker.evaluate({"extra": ""})):
            print(f"{r.name}{r.specifier}")
PYEOF
)
    "${pip[@]}" "${fetch[@]}"
    "${pip[@]}" --no-deps "$wheels"/*.whl
    rm -rf "$wheels"
    echo "$stamp" > "$stamp_file"
  else
    say "rebuilding gsvloc in $BUILD"
    "${pip[@]}" "${build_flags[@]}" --no-deps -e .
  fi
}

setup() {
  ensure_system_packages
  ensure_flann_headers
  ensure_venv
}

run_tests() {
  local failed=0
  say "C++ tests (ctest)"
  ctest --test-dir "$BUILD" --output-on-failure --no-tests=error -j "$(nproc)" || failed=1
  say "Python tests (pytest)"
  # pytest exits 5 when it collects no test: that counts as a failure too.
  "$PY" -m pytest "$@" || failed=1
  if [ "$failed" -ne 0 ]; then
    say "FAILED"
    return 1
  fi
  say "all tests passed"
}

run_demo() {
  # Simulate a 1 km drive, import its panoramas, localize it, evaluate it: the report goes to gsvloc-demo/.
  "$VENV/bin/gsvloc" demo --out "$ROOT/gsvloc-demo" --photos "$SHARED/data" "$@"
}

run_bench() {
  say "C++ microbenchmarks (Google Benchmark)"
  "$BUILD/bench/backproject_bench" --benchmark_min_time=0.2
  "$BUILD/bench/render_bench" --benchmark_min_time=0.2
  say "Python side-by-side benchmarks"
  "$PY" bench/bench_backproject.py
  "$PY" bench/bench_store.py
  "$PY" bench/bench_matching.py
  "$PY" bench/bench_simulate.py
  "$PY" bench/bench_localize.py
  "$PY" bench/bench_bundle.py
  "$PY" bench/bench_streetview.py --singapore
}

run_sanitize() {
  # AddressSanitizer and UndefinedBehaviorSanitizer over the native code: any report fails the run.
  local build="$ROOT/build-sanitize" flags="-fsanitize=address,undefined -fno-sanitize-recover=undefined"
  say "building the core, the bindings and the C++ tests with $flags in $build"
  cmake -S "$ROOT" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    "-DCMAKE_CXX_FLAGS=$flags -fno-omit-frame-pointer" "-DCMAKE_EXE_LINKER_FLAGS=$flags" \
    "-DCMAKE_SHARED_LINKER_FLAGS=$flags" "-DCMAKE_MODULE_LINKER_FLAGS=$flags" \
    -DGSVLOC_BUILD_PYTHON=ON -DGSVLOC_BUILD_TESTS=ON -DGSVLOC_BUILD_BENCH=OFF \
    "-DPython_EXECUTABLE=$PY" "-Dpybind11_DIR=$("$PY" -m pybind11 --cmakedir)" >/dev/null
  cmake --build "$build" -j "$(nproc)"
  local -x ASAN_OPTIONS="detect_leaks=0:abort_on_error=1:strict_string_checks=1"
  local -x UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
  say "C++ tests under the sanitizers"
  ctest --test-dir "$build" --output-on-failure --no-tests=error -j "$(nproc)"
  say "binding tests under the sanitizers (the sanitized gsvloc._core, LD_PRELOAD of the ASan runtime)"
  # The ASan runtime first, and libstdc++ with it: the python binary does not link libstdc++, and ASan's
  # __cxa_throw interceptor must find the real one when the first C++ exception is thrown.
  local preload
  preload="$(g++ -print-file-name=libasan.so):$(g++ -print-file-name=libstdc++.so)"
  LD_PRELOAD="$preload" GSVLOC_CORE_OVERRIDE="$(ls "$build"/_core*.so)" \
    "$PY" -m pytest -m bindings -p no:cacheprovider "$@"
  say "no sanitizer report"
}

cmd="${1:-setup}"
[ "$#" -gt 0 ] && shift
case "$cmd" in
  setup) setup ;;
  test) setup; run_tests "$@" ;;
  demo) setup; run_demo "$@" ;;
  bench) setup; run_bench "$@" ;;
  sanitize) setup; run_sanitize "$@" ;;
  wheel) setup; "$ROOT/scripts/wheel.sh" build ;;
  wheel-test) setup; "$ROOT/scripts/wheel.sh" test ;;
  -h|--help|help) sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//' ;;
  *) die "unknown command '$cmd' (expected: setup, test, demo, bench, sanitize, wheel, wheel-test)" ;;
esac
