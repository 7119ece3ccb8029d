#!/usr/bin/env bash
# Fly a user-provided ArduCopter SITL binary (the real flight code) over sparo-sim's physics
# (quadrotor, SPARO gripper, targets, ground) with ArduPilot's JSON backend, all on loopback.
#
#   sitl/run_arducopter_json.sh ARDUCOPTER_BINARY MISSION [--speedup K] [--instance N]
#        [--ardupilot-dir DIR] [--udp|--tcp] [--physics-rate HZ] [--truth-port P]
#        [--start-perched TARGET] [--home LAT,LON,ALT,HDG] [--events-log FILE]
#        [--fast-boot S] [--gcs HOST:PORT] [--wind N,E,D] [--gust STD[,TAU]] [--seed N]
#        [--payload-kg M] [--target-offset DX,DY,DZ] [--position-source rtk|gps|extnav]
#        [--mocap-port P] [--wipe] [--dry]
#
#   --speedup K        ArduPilot's --speedup (default 1); it runs at min(K, what the backend manages)
#   --instance N       ArduPilot's -I N: JSON physics on udp 9002+10N, MAVLink ports +10N, own eeprom
#   --ardupilot-dir D  ArduPilot source tree for copter.parm + copter-X.parm (default $ARDUPILOT_DIR,
#                      else guessed from BINARY in D/build/sitl/bin/)
#   --udp (default)    SERIAL0 sends MAVLink to 127.0.0.1:14540+10N -> connect udpin://127.0.0.1:14540
#   --tcp              SERIAL0 is a TCP server on 5760+10N          -> connect tcpout://127.0.0.1:5760
#   --physics-rate HZ  fixed physics step of the backend (default 1200; 400 runs ~3x faster)
#   --truth-port P     the backend's JSON truth channel on udp 127.0.0.1:P (tests read it)
#   --start-perched T  start hanging from mission target T instead of on the ground
#   --events-log FILE  the backend appends the gripper's and collisions' events there (JSON lines)
#   --fast-boot S      the backend lets ArduPilot run at --speedup for the first S s of simulated
#                      time (or until it arms), then holds it at 1x: the estimator's boot goes fast,
#                      the flight does not (the companion streams by the wall clock)
#   --gcs HOST:PORT    SERIAL1 sends MAVLink to a ground station there (MAVProxy, QGroundControl
#                      listening with udpin:HOST:PORT); it can command the vehicle too
#   --wind, --gust, --seed, --payload-kg, --target-offset
#                      the physics' (sparo-sim's options of the same names): wind and seeded gusts,
#                      extra mass, a survey error (the targets moved, the mission file not)
#   --position-source  rtk (default): the simulated GPS reports RTK fixed at 1 cm (sitl-rtk.parm);
#                      gps: 1.5 m (sitl-gps.parm) - the position gate refuses that;
#                      extnav: no GPS, EKF3 on external navigation (sparo-arducopter-mocap.parm,
#                      sitl-extnav.parm): the backend serves the truth pose as a VRPN rigid body
#                      "sparo" on tcp 127.0.0.1:P (--mocap-port, default 3883+10N) for the
#                      companion to forward (sparo-mission run --mocap vrpn://127.0.0.1:P/sparo)
#   --wipe             start ArduPilot from default parameters (eeprom.bin wiped)
#   --dry              print the two commands instead of running them
#
# Environment: ARDUPILOT_DIR (see above), PYTHON (interpreter with sparo_sim, default python3),
# SPARO_SITL_RUN_DIR (working directories, default sitl/run/).
#
# Expect ~40 s of simulated time before ArduCopter can arm (EKF origin ~19 s, GPS in use ~41 s):
# at 1x that is 40 s of waiting. --speedup helps up to what the lockstep pair sustains (estimated
# ~2-2.5x with 1200 Hz physics, ~6x with --physics-rate 400; docs/ardupilot-json-sitl.md).
# Stop with Ctrl-C: ArduPilot is stopped first, then the backend (a SITL blocked on a missing
# backend ignores SIGTERM).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/ardupilot_tree.sh"
usage() { sed -n '5,37p' "$0" | sed 's/^# \{0,1\}//' >&2; exit 2; }
die() { echo "run_arducopter_json.sh: $*" >&2; exit 2; }

[[ $# -ge 2 ]] || usage
binary="$1"; mission="$2"; shift 2
[[ -x "$binary" ]] || die "not an executable: $binary"
[[ -f "$mission" ]] || die "no such mission file: $mission"

speedup=1 instance=0 transport=udp rate=1200 truth_port="" perched="" wipe=0 dry=0 events_log="" fast_boot="" gcs="" source=rtk mocap_port=""
physics_args=()   # passed to the backend as they are; it checks them (one line, exit 2)
ardupilot_dir="${ARDUPILOT_DIR:-}"
home="-35.363261,149.165230,584,0"   # ArduPilot's CMAC test field; heading 0 = nose north
while [[ $# -gt 0 ]]; do
  case "$1" in
    --speedup) speedup="${2:?--speedup needs K}"; shift ;;
    --instance) instance="${2:?--instance needs N}"; shift ;;
    --ardupilot-dir) ardupilot_dir="${2:?}"; shift ;;
    --udp) transport=udp ;;
    --tcp) transport=tcp ;;
    --physics-rate) rate="${2:?}"; shift ;;
    --truth-port) truth_port="${2:?}"; shift ;;
    --start-perched) perched="${2:?}"; shift ;;
    --events-log) events_log="${2:?}"; shift ;;
    --fast-boot) fast_boot="${2:?}"; shift ;;
    --home) home="${2:?}"; shift ;;
    --gcs) gcs="${2:?--gcs needs HOST:PORT}"; shift ;;
    # as OPTION=VALUE for the backend: a value starting with "-" (a wind from the north) is not an option
    --wind|--gust|--seed|--payload-kg|--target-offset) physics_args+=("$1=${2:?$1 needs a value}"); shift ;;
    --wind=*|--gust=*|--seed=*|--payload-kg=*|--target-offset=*) physics_args+=("$1") ;;
    --position-source) source="${2:?--position-source needs rtk, gps or extnav}"; shift ;;
    --mocap-port) mocap_port="${2:?--mocap-port needs P}"; shift ;;
    --wipe) wipe=1 ;;
    --dry) dry=1 ;;
    -h|--help) usage ;;
    *) echo "run_arducopter_json.sh: unknown option $1" >&2; usage ;;
  esac
  shift
done
[[ "$instance" =~ ^[0-9]+$ ]] || die "--instance must be a number"
[[ "$source" == rtk || "$source" == gps || "$source" == extnav ]] || { echo "$(basename "$0"): --position-source must be rtk, gps or extnav" >&2; exit 2; }
[[ -z "$gcs" || "$gcs" =~ ^[^:]+:[0-9]+$ ]] || die "--gcs must be HOST:PORT"

ardupilot_dir="$(ardupilot_dir "$binary" "$ardupilot_dir")"
[[ -n "$ardupilot_dir" ]] || die "set ARDUPILOT_DIR (or --ardupilot-dir) to the ArduPilot source tree: copter.parm is needed"
# Both namings of our parameters (4.8: sparo-arducopter.parm; 4.6 and older, e.g. 4.5.7:
# the legacy file): a binary silently ignores names it does not know in a defaults file
# (AP_Param::load_defaults_file), and no name of one file exists on the other firmware
# (tests/unit/test_param_names_on_firmware.py), so each binary takes its own and nothing else.
ours="$here/params/sparo-arducopter.parm,$here/params/sparo-arducopter-legacy.parm"
source_files="$here/params/sitl-$source.parm"
[[ "$source" == extnav ]] && source_files="$here/params/sparo-arducopter-mocap.parm,$source_files"
defaults="$(copter_defaults "$ardupilot_dir" JSON),$ours,$here/params/sitl-json.parm,$source_files"   # later files override earlier ones
for f in ${defaults//,/ }; do [[ -f "$f" ]] || die "missing parameter file: $f"; done

if [[ "$transport" == tcp ]]; then
  serial0="tcp:0"; connect="tcpout://127.0.0.1:$((5760 + 10 * instance))"
else
  port=$((14540 + 10 * instance)); serial0="udpclient:127.0.0.1:$port"; connect="udpin://127.0.0.1:$port"
fi

python="${PYTHON:-python3}"
backend_cmd=("$python" -m sparo_sim.json_backend "$(cd "$(dirname "$mission")" && pwd)/$(basename "$mission")"
             --instance "$instance" --physics-rate "$rate")
[[ -n "$truth_port" ]] && backend_cmd+=(--truth-port "$truth_port")
[[ -n "$perched" ]] && backend_cmd+=(--start-perched "$perched")
[[ -n "$events_log" ]] && backend_cmd+=(--events-log "$(cd "$(dirname "$events_log")" && pwd)/$(basename "$events_log")")
[[ -n "$fast_boot" ]] && backend_cmd+=(--fast-boot "$fast_boot")
[[ "$source" == extnav ]] && backend_cmd+=(--mocap-port "${mocap_port:-$((3883 + 10 * instance))}")
(( ${#physics_args[@]} )) && backend_cmd+=("${physics_args[@]}")
# --rate: SITL's initial frame rate; it then follows the step of our timestamps anyway.
sitl_cmd=("$(cd "$(dirname "$binary")" && pwd)/$(basename "$binary")" --model JSON --speedup "$speedup"
          --rate "$rate" -I "$instance" --home "$home" --defaults "$defaults" --serial0 "$serial0")
[[ -n "$gcs" ]] && sitl_cmd+=(--serial1 "udpclient:$gcs")   # a second client: the ground station
(( wipe )) && sitl_cmd+=(--wipe)

if (( dry )); then printf '%q ' "${backend_cmd[@]}"; echo; printf '%q ' "${sitl_cmd[@]}"; echo; exit 0; fi

rundir="${SPARO_SITL_RUN_DIR:-$here/run}/json-instance-$instance"   # eeprom.bin, logs/, backend.log
mkdir -p "$rundir"
backend_log="$rundir/backend.log"
# Own sessions: a Ctrl-C on the terminal reaches only this script, which stops them in order.
detach=(); command -v setsid >/dev/null && detach=(setsid)

sitl_pid="" backend_pid=""
alive() { [[ -n "$1" ]] && kill -0 "$1" 2>/dev/null; }
stop_pid() {  # stop_pid PID SIGNAL NAME: signal, wait up to 5 s, then SIGKILL
  local pid="$1" sig="$2" name="$3" i
  alive "$pid" || return 0
  kill "-$sig" "$pid" 2>/dev/null || true
  for i in $(seq 50); do alive "$pid" || { wait "$pid" 2>/dev/null || true; return 0; }; sleep 0.1; done
  echo "run_arducopter_json.sh: $name ignored SIG$sig, killing it" >&2
  kill -KILL "$pid" 2>/dev/null || true
  wait "$pid" 2>/dev/null || true
}
cleanup() {
  trap - EXIT INT TERM
  stop_pid "$sitl_pid" TERM arducopter      # first: it needs the backend to leave its wait
  stop_pid "$backend_pid" INT backend
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

(cd "$here" && exec "${detach[@]}" "${backend_cmd[@]}") >"$backend_log" 2>&1 &
backend_pid=$!
for _ in $(seq 300); do   # until the backend listens (30 s; importing numpy takes a moment)
  grep -q "listening on" "$backend_log" 2>/dev/null && break
  alive "$backend_pid" || { cat "$backend_log" >&2; die "the backend did not start"; }
  sleep 0.1
done
grep -q "listening on" "$backend_log" || { cat "$backend_log" >&2; die "the backend did not come up in 30 s"; }
sed -n '1p' "$backend_log" >&2

echo "ArduCopter SITL instance $instance over sparo-sim physics (--model JSON), speedup $speedup" >&2
echo "parameters: $defaults" >&2
echo "connect with: sparo-mission run MISSION --connect $connect   (backend log: $backend_log)" >&2
(cd "$rundir" && exec "${detach[@]}" "${sitl_cmd[@]}") &
sitl_pid=$!

# Until either one ends (or Ctrl-C / SIGTERM); the EXIT trap then stops the other, in order.
status=0
while alive "$sitl_pid" && alive "$backend_pid"; do sleep 0.5; done
if ! alive "$backend_pid"; then
  echo "run_arducopter_json.sh: the backend exited; stopping ArduPilot" >&2
  tail -n 5 "$backend_log" >&2
  status=3
fi
exit "$status"
