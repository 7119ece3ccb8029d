#!/usr/bin/env bash
# Start a user-provided ArduCopter SITL binary (ArduPilot's own multicopter physics) with
# ArduPilot's SITL defaults and sparo-mission's parameter file, on loopback, for
# `sparo-mission run MISSION --connect URL`.
#
#   sitl/run_arducopter.sh ARDUCOPTER_BINARY [--tcp|--udp] [--instance N] [--model x|+|quad]
#                          [--legacy] [--speedup X] [--home LAT,LON,ALT,HDG]
#                          [--ardupilot-dir DIR] [--gcs HOST:PORT] [--position-source rtk|gps]
#                          [--wipe] [--dry]
#
#   --tcp (default)  MAVLink on SERIAL0 as a TCP server on 127.0.0.1:5760+10*N
#                    -> sparo-mission run MISSION --connect tcpout://127.0.0.1:5760
#   --udp            SERIAL0 as a UDP client sending to 127.0.0.1:14550+10*N
#                    -> sparo-mission run MISSION --connect udpin://127.0.0.1:14550
#   --instance N     ArduPilot's -I N: shifts every port by 10*N and uses its own eeprom
#   --model M        x (default: quad X, FRAME_TYPE 1, our vehicle's frame); + or quad: ArduPilot's
#                    plus frame (FRAME_TYPE 0) - in SITL "quad" is the plus frame, not X
#   --legacy         the binary is 4.6 or older (SYSID_MYGCS, WPNAV_SPEED, ANGLE_MAX ... names)
#   --ardupilot-dir D  ArduPilot source tree for copter.parm (default $ARDUPILOT_DIR, else the
#                    tree the binary was built in, D/build/sitl/bin/arducopter)
#   --gcs HOST:PORT  SERIAL1 sends MAVLink to a ground station there (MAVProxy, QGroundControl
#                    listening with udpin:HOST:PORT); it can command the vehicle too
#   --position-source rtk (default): the simulated GPS reports RTK fixed at 1 cm (sitl-rtk.parm);
#                    gps: 1.5 m (sitl-gps.parm) - the position gate refuses that
#   --wipe           start from default parameters (eeprom.bin wiped), then load the files
#   --dry            print the command instead of running it
#
# Parameters, later files winning: ArduPilot's copter.parm (+ copter-X.parm for x), ours
# (sparo-arducopter.parm), then sitl-quad.parm (battery thresholds for SITL's 3S pack).
# The binary keeps its parameters in eeprom.bin in the working directory; this script runs it in
# sitl/run/instance-N/ so runs do not mix. The JSON-physics (sparo-sim lockstep) case is
# sitl/run_arducopter_json.sh, not this script.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/ardupilot_tree.sh"
usage() { sed -n '6,28p' "$0" | sed 's/^# \{0,1\}//' >&2; exit 2; }

[[ $# -ge 1 ]] || usage
binary="$1"; shift
[[ -x "$binary" ]] || { echo "run_arducopter.sh: not an executable: $binary" >&2; exit 2; }

transport=tcp instance=0 model=x legacy=0 speedup=1 wipe=0 dry=0 ap_dir="" gcs="" source=rtk
home="-35.363261,149.165230,584,0"   # ArduPilot's CMAC test field; heading 0 = nose north
while [[ $# -gt 0 ]]; do
  case "$1" in
    --tcp) transport=tcp ;;
    --udp) transport=udp ;;
    --instance) instance="${2:?--instance needs N}"; shift ;;
    --model) model="${2:?--model needs x, + or quad}"; shift ;;
    --ardupilot-dir) ap_dir="${2:?}"; shift ;;
    --legacy) legacy=1 ;;
    --speedup) speedup="${2:?}"; shift ;;
    --home) home="${2:?}"; shift ;;
    --gcs) gcs="${2:?--gcs needs HOST:PORT}"; shift ;;
    --position-source) source="${2:?--position-source needs rtk or gps}"; shift ;;
    --wipe) wipe=1 ;;
    --dry) dry=1 ;;
    -h|--help) usage ;;
    *) echo "run_arducopter.sh: unknown option $1" >&2; usage ;;
  esac
  shift
done
[[ "$instance" =~ ^[0-9]+$ ]] || { echo "run_arducopter.sh: --instance must be a number" >&2; exit 2; }
[[ "$source" == rtk || "$source" == gps ]] || { echo "$(basename "$0"): --position-source must be rtk or gps" >&2; exit 2; }
[[ -z "$gcs" || "$gcs" =~ ^[^:]+:[0-9]+$ ]] || { echo "run_arducopter.sh: --gcs must be HOST:PORT" >&2; exit 2; }
case "$model" in x|X) model=x ;; quad|+) ;; *) echo "run_arducopter.sh: --model must be x, + or quad" >&2; exit 2 ;; esac
ap_dir="$(ardupilot_dir "$binary" "$ap_dir")"
[[ -n "$ap_dir" ]] || { echo "run_arducopter.sh: set ARDUPILOT_DIR (or --ardupilot-dir) to the ArduPilot source tree: its copter.parm is needed" >&2; exit 2; }

params="$here/params/sparo-arducopter.parm"
(( legacy )) && params="$here/params/sparo-arducopter-legacy.parm"
# only the last --defaults option counts, so one comma list; later files override earlier ones
defaults="$(copter_defaults "$ap_dir" "$model"),$params,$here/params/sitl-quad.parm,$here/params/sitl-$source.parm"
rundir="${SPARO_SITL_RUN_DIR:-$here/run}/instance-$instance"

if [[ "$transport" == tcp ]]; then
  port=$((5760 + 10 * instance))
  # tcp:0 = TCP server on 5760 + 10*I. Given explicitly (without ":wait", which is SITL's
  # default for serial0) the autopilot boots at once, so GPS/EKF are ready (~40 s at 1x) by the
  # time the mission connects; `preflight` waits for readiness either way.
  serial0="tcp:0"
  connect="tcpout://127.0.0.1:$port"
  # SITL's TCP servers bind 0.0.0.0; the build script's shim makes every bind 127.0.0.1
  shim="$(dirname "$ap_dir")/bind_loopback.so"
  [[ -f "$shim" ]] && export LD_PRELOAD="$shim${LD_PRELOAD:+:$LD_PRELOAD}"
else
  port=$((14550 + 10 * instance))
  serial0="udpclient:127.0.0.1:$port"
  connect="udpin://127.0.0.1:$port"
fi

cmd=("$binary" --model "$model" --speedup "$speedup" -I "$instance" --home "$home"
     --defaults "$defaults" --serial0 "$serial0")
[[ -n "$gcs" ]] && cmd+=(--serial1 "udpclient:$gcs")   # a second client: the ground station
(( wipe )) && cmd+=(--wipe)

echo "ArduCopter SITL instance $instance, model $model, parameters $(basename "$params")" >&2
echo "connect with: sparo-mission run MISSION --connect $connect" >&2
if (( dry )); then
  [[ -n "${LD_PRELOAD:-}" ]] && printf 'LD_PRELOAD=%q ' "$LD_PRELOAD"
  printf '%q ' "${cmd[@]}"; echo; exit 0
fi

mkdir -p "$rundir" && cd "$rundir"
exec "${cmd[@]}"
