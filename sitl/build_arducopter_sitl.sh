#!/usr/bin/env bash
# Build ArduCopter's SITL binary from ArduPilot on GitHub, for the dry runs and tests that fly
# ArduPilot's own flight code (docs/arducopter-sitl.md), and the loopback shim run_arducopter.sh
# preloads. ArduPilot is a third-party tool like a compiler: it goes OUTSIDE this repository.
#
#   sitl/build_arducopter_sitl.sh [options] AP_DIR
#
#   AP_DIR        where the ArduPilot checkout goes, e.g. ~/.cache/ardupilot/ardupilot (the tests
#                 find the binary at ~/.cache/ardupilot/ardupilot/build/sitl/bin/arducopter);
#                 an existing checkout is reused (fetch + checkout of --ref)
#   --ref REF     commit, tag or branch to build (default: the commit the parameter names were
#                 verified against, ArduCopter 4.8.0-dev; a stable release: its Copter-4.x.y tag)
#   --repo URL    the ArduPilot repository (default https://github.com/ArduPilot/ardupilot.git; a
#                 fork or a local mirror works the same)
#   --jobs N      parallel compile jobs (default: all cores; ~15 min for ./waf copter on 2 cores)
#   --venv DIR    Python venv for ArduPilot's build tools (default: AP_DIR/../ap-venv)
#   --skip-build  stop after ./waf configure
#   --print       print what would run, run nothing
#
# Needs: git, a C/C++ toolchain (gcc, g++), python3 with venv, network access to GitHub.
# Afterwards: export ARDUCOPTER=AP_DIR/build/sitl/bin/arducopter
#
# Why each step (measured building ArduCopter 4.8.0-dev on Debian/x86_64):
# - only the submodules a SITL build compiles are fetched (waf, mavlink with its pymavlink,
#   DroneCAN, littlefs, lwip where the release has them): the full recursive update also fetches
#   ChibiOS, gtest and others, hundreds of MB a SITL build never reads;
# - `./waf configure --board sitl --no-submodule-update --disable-tests`: waf would otherwise
#   re-sync (all) submodules itself, and the unit tests need gtest;
# - waf's code generators need empy 3 (empy 4 changed its API), pexpect, future, lxml, pymavlink,
#   dronecan in the Python that runs waf: a venv of their own, not the project's;
# - SITL's `tcp:N` serial servers bind 0.0.0.0; bind_loopback.so (built from sitl/bind_loopback.c
#   next to AP_DIR, where run_arducopter.sh looks for it) makes every bind 127.0.0.1.
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="https://github.com/ArduPilot/ardupilot.git"
# upstream ArduPilot master, 2026-03-21: ArduCopter 4.8.0-dev, what tests/data/arducopter-4.8-params.json lists
REF="64a9c7877bcfd358903a0dbbe6c67711fc0838e5"
JOBS="$(nproc 2>/dev/null || echo 2)"
VENV=""
SKIP_BUILD=0
PRINT=0
AP_DIR=""

usage() { sed -n '2,21p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; }
die() { echo "build_arducopter_sitl.sh: $*" >&2; exit 2; }

while (( $# )); do
  case "$1" in
    --ref) [[ $# -ge 2 ]] || die "--ref needs a commit, tag or branch"; REF="$2"; shift 2 ;;
    --repo) [[ $# -ge 2 ]] || die "--repo needs a URL"; REPO="$2"; shift 2 ;;
    --jobs) [[ $# -ge 2 && "$2" =~ ^[0-9]+$ && "$2" -ge 1 ]] || die "--jobs must be a number >= 1"; JOBS="$2"; shift 2 ;;
    --venv) [[ $# -ge 2 ]] || die "--venv needs a directory"; VENV="$2"; shift 2 ;;
    --skip-build) SKIP_BUILD=1; shift ;;
    --print) PRINT=1; shift ;;
    -h|--help) usage; exit 0 ;;
    -*) die "unknown option $1 (see --help)" ;;
    *) [[ -z "$AP_DIR" ]] || die "one AP_DIR only (got $AP_DIR and $1)"; AP_DIR="$1"; shift ;;
  esac
done
[[ -n "$AP_DIR" ]] || die "AP_DIR: where the ArduPilot checkout goes is missing (e.g. ~/.cache/ardupilot/ardupilot; see --help)"
if (( ! PRINT )); then mkdir -p "$(dirname "$AP_DIR")" || die "AP_DIR: cannot create $(dirname "$AP_DIR")"; fi
AP_DIR="$(cd "$(dirname "$AP_DIR")" 2>/dev/null && pwd || dirname "$AP_DIR")/$(basename "$AP_DIR")"
case "$AP_DIR/" in "$(cd "$HERE/.." && pwd)/"*) die "AP_DIR: $AP_DIR is inside this repository; put ArduPilot outside it" ;; esac
EXT="$(dirname "$AP_DIR")"
VENV="${VENV:-$EXT/ap-venv}"

run() {  # run a command, or print it with --print
  if (( PRINT )); then printf '%q ' "$@"; echo; else "$@"; fi
}

echo "== ArduPilot $REF from $REPO into $AP_DIR" >&2
if [[ ! -d "$AP_DIR/.git" ]]; then
  # over the network blobless (the history's trees and commits, file contents only for what is
  # checked out: a fraction of ArduPilot's 3 GB history); a local repository is cloned as it is
  filter=()
  [[ "$REPO" =~ ^(https?|ssh|git):// || "$REPO" =~ ^[^/]+@[^/]+: ]] && filter=(--filter=blob:none)
  run git clone "${filter[@]}" --no-checkout "$REPO" "$AP_DIR"
else
  run git -C "$AP_DIR" fetch --tags "$REPO"
fi
# a commit that is no branch tip is fetched by its id (GitHub allows it)
run git -C "$AP_DIR" fetch "$REPO" "$REF" || true
run git -C "$AP_DIR" checkout -q --detach "$REF" 2>/dev/null || run git -C "$AP_DIR" checkout -q --detach FETCH_HEAD

echo "== submodules a SITL build needs" >&2
wanted=(modules/waf modules/mavlink modules/DroneCAN/DSDL modules/DroneCAN/dronecan_dsdlc
        modules/DroneCAN/libcanard modules/DroneCAN/pydronecan modules/littlefs modules/lwip)
if (( PRINT )); then
  present=("${wanted[@]}")
else
  known="$(git -C "$AP_DIR" config -f .gitmodules --get-regexp '^submodule\..*\.path$' | awk '{print $2}')"
  present=()
  for path in "${wanted[@]}"; do
    grep -qxF "$path" <<<"$known" && present+=("$path")   # older releases have fewer of them
  done
fi
run git -C "$AP_DIR" submodule update --init --jobs 4 -- "${present[@]}"
# pymavlink lives inside modules/mavlink (waf's mavgen imports it from there)
run git -C "$AP_DIR/modules/mavlink" submodule update --init -- pymavlink

echo "== Python venv for waf: $VENV" >&2
if [[ ! -x "$VENV/bin/python" ]] || (( PRINT )); then run python3 -m venv "$VENV"; fi
run "$VENV/bin/pip" install -q --upgrade pip
run "$VENV/bin/pip" install -q "empy==3.3.4" pexpect future lxml pymavlink dronecan setuptools wheel

echo "== ./waf configure --board sitl" >&2
run env -C "$AP_DIR" PATH="$VENV/bin:$PATH" ./waf configure --board sitl --no-submodule-update --disable-tests
if (( SKIP_BUILD )); then
  echo "--skip-build: stopping before ./waf copter" >&2
  exit 0
fi

echo "== ./waf copter -j$JOBS" >&2
run env -C "$AP_DIR" PATH="$VENV/bin:$PATH" ./waf copter -j"$JOBS"

echo "== loopback shim $EXT/bind_loopback.so" >&2
run gcc -shared -fPIC -O2 -Wall -Wextra -o "$EXT/bind_loopback.so" "$HERE/bind_loopback.c" -ldl

(( PRINT )) || "$AP_DIR/build/sitl/bin/arducopter" --help >/dev/null 2>&1 || true
echo "done: export ARDUCOPTER=$AP_DIR/build/sitl/bin/arducopter" >&2
