#!/usr/bin/env bash
# The portable wheel in a clean room (scripts/dev.sh wheel-test).
#
#   scripts/wheel_cleanroom.sh dist/gsvloc-*-manylinux_*.whl
#
# In a private mount namespace, /usr/lib/x86_64-linux-gnu is replaced by a
# folder that holds only glibc (the files of Debian's libc6) and the libraries
# of the Python installation itself (those its interpreter and standard-library
# extension modules link). /usr/local/lib, the compilers' folders, Debian's
# Python packages and ../shared are hidden too, and the room has no network
# libraries to download with. Then:
#   1. glibc room: gsvloc._core is loaded on its own (NumPy's wheel itself
#      needs libstdc++, so the package cannot be imported here) and runs the
#      native self-check of tests/wheel_smoke.py --native-only;
#   2. manylinux room: the same, plus libstdc++.so.6 and libgcc_s.so.1, which
#      the manylinux policy lets every wheel (NumPy's, OpenCV's) take from
#      the system. A fresh venv installs the wheel from a local wheelhouse,
#      runs tests/wheel_smoke.py, and `gsvloc demo` in an empty folder.
# Root is needed for the mount namespace; otherwise a user namespace is tried.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="${GSVLOC_WHEEL_PYTHON:-$ROOT/.venv/bin/python}"
CACHE="${GSVLOC_WHEEL_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/gsvloc-wheel}"
SYSTEM_PYTHON="${GSVLOC_CLEANROOM_PYTHON:-/usr/bin/python3}"  # Debian's, not one on a private path
LIBDIR=/usr/lib/x86_64-linux-gnu

say() { printf '[wheel-test] %s\n' "$*" >&2; }
die() { say "error: $*"; exit 1; }

WHEEL="$(realpath "${1:?usage: scripts/wheel_cleanroom.sh WHEEL}")"
[ -f "$WHEEL" ] || die "no wheel at $1"
WORK="$(mktemp -d /tmp/gsvloc-cleanroom.XXXXXX)"
trap 'rm -rf "$WORK"' EXIT

# The wheel's dependencies, downloaded beforehand: the room installs offline.
say "wheelhouse: the wheel's dependencies for $("$SYSTEM_PYTHON" --version)"
mkdir -p "$CACHE/wheelhouse"
"$PY" -m pip download -q --disable-pip-version-check --only-binary :all: \
  --python-version "$("$SYSTEM_PYTHON" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')" \
  -d "$CACHE/wheelhouse" "$WHEEL"

# lib_closure FILE... -> the shared libraries those files load, recursively (resolved paths).
lib_closure() {
  ldd "$@" 2>/dev/null | awk '/=> \// {print $3} /^\s*\/.*ld-linux/ {print $1}' | sort -u
}

make_room_libs() {  # make_room_libs DIR [extra sonames...]
  local dir="$1"; shift
  mkdir -p "$dir"
  local -a keep=()
  mapfile -t keep < <(dpkg -L libc6 | grep -E '^/(usr/)?lib/x86_64-linux-gnu/[^/]+\.so(\.[0-9]+)*$')
  mapfile -t -O "${#keep[@]}" keep < <(lib_closure "$SYSTEM_PYTHON" \
    "$("$SYSTEM_PYTHON" -c 'import sysconfig; print(sysconfig.get_path("platstdlib"))')"/lib-dynload/*.so)
  local soname
  for soname in "$@"; do keep+=("$LIBDIR/$soname"); done
  local lib
  for lib in "${keep[@]}"; do
    [ -e "$lib" ] || continue
    cp -L "$lib" "$dir/$(basename "$lib")"
  done
}

make_room_libs "$WORK/glibc-room"
make_room_libs "$WORK/manylinux-room" libstdc++.so.6 libgcc_s.so.1
cp "$ROOT/tests/wheel_smoke.py" "$WORK/wheel_smoke.py"
mkdir -p "$WORK/empty" "$WORK/demo"

# in_room LIBS COMMAND...: run COMMAND with LIBS as the only system libraries.
in_room() {
  local libs="$1"; shift
  local -a unshare_cmd=(unshare --mount --propagation private)
  [ "$(id -u)" -eq 0 ] || unshare_cmd+=(--map-root-user)
  "${unshare_cmd[@]}" -- bash -euo pipefail -c '
    libs="$1"; empty="$2"; shared="$3"; shift 3
    for d in /usr/local/lib /usr/lib/gcc /usr/lib/python3/dist-packages /opt "$shared"; do
      if [ -d "$d" ]; then mount --bind "$empty" "$d"; fi
    done
    mount --bind "$libs" /usr/lib/x86_64-linux-gnu  # last: mount itself needs libmount
    exec env -i PATH=/usr/bin:/bin HOME="$empty" LANG=C.UTF-8 MPLBACKEND=Agg "$@"
  ' room "$libs" "$WORK/empty" "$(realpath -m "$ROOT/../shared")" "$@"
}

say "room check: no libstdc++, libX11, OpenCV or Ceres in the glibc room"
in_room "$WORK/glibc-room" "$SYSTEM_PYTHON" -c '
import ctypes, sys
for name in ("libstdc++.so.6", "libX11.so.6", "libopencv_core.so.406", "libceres.so.3", "libglog.so.1"):
    try:
        ctypes.CDLL(name)
    except OSError:
        continue
    sys.exit(f"the room still has {name}")
print("[wheel-test] the room hides them")'

say "fresh venv in the manylinux room: python3 -m venv, pip install (offline) $(basename "$WHEEL")"
in_room "$WORK/manylinux-room" "$SYSTEM_PYTHON" -m venv "$WORK/venv"
in_room "$WORK/manylinux-room" "$WORK/venv/bin/python" -m pip install -q --no-index \
  --disable-pip-version-check --find-links "$CACHE/wheelhouse" "$WHEEL"

say "1. glibc room: the native module alone"
in_room "$WORK/glibc-room" "$WORK/venv/bin/python" "$WORK/wheel_smoke.py" --native-only

say "2. manylinux room: the smoke test"
(cd "$WORK/empty" && in_room "$WORK/manylinux-room" "$WORK/venv/bin/python" "$WORK/wheel_smoke.py")

say "2. manylinux room: gsvloc demo in an empty folder"
in_room "$WORK/manylinux-room" bash -c 'cd "$1" && shift && "$@"' demo "$WORK/demo" \
  "$WORK/venv/bin/gsvloc" demo --out "$WORK/demo/out" ${GSVLOC_WHEEL_DEMO_ARGS:---length-m 300}
say "the wheel passed the clean-room checks"
