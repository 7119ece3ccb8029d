# Sourced by sitl/run_arducopter.sh and sitl/run_arducopter_json.sh: where ArduPilot's own SITL
# default parameters are. sim_vehicle.py always loads Tools/autotest/default_params/copter.parm
# first; without it a wiped SITL never arms ("PreArm: 3D Accel calibration needed": that file
# marks the simulated IMU as calibrated, among other things), so our scripts load it too.

# ardupilot_dir BINARY EXPLICIT_DIR: prints the ArduPilot source tree (EXPLICIT_DIR, else
# $ARDUPILOT_DIR, else the tree BINARY was built in: DIR/build/sitl/bin/arducopter), or nothing.
ardupilot_dir() {
  local binary="$1" dir="${2:-${ARDUPILOT_DIR:-}}"
  if [[ -z "$dir" ]]; then
    dir="$(cd "$(dirname "$binary")/../../.." 2>/dev/null && pwd || true)"
  fi
  [[ -n "$dir" && -f "$dir/Tools/autotest/default_params/copter.parm" ]] && echo "$dir"
  return 0
}

# copter_defaults DIR MODEL: ArduPilot's copter.parm, plus copter-X.parm for an X frame
# (copter.parm alone is the plus frame, FRAME_TYPE 0), comma separated for --defaults. Older
# trees (4.5.7) have no copter-X.parm (sim_vehicle.py sets FRAME_TYPE over MAVLink after boot),
# and SITL refuses to start on a missing defaults file: then our sitl-frame-x.parm, the same
# FRAME_TYPE 1.
copter_defaults() {
  local params="$1/Tools/autotest/default_params" model="$2" x
  x="$params/copter-X.parm"
  [[ -f "$x" ]] || x="$params/copter-x.parm"
  [[ -f "$x" ]] || x="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)/params/sitl-frame-x.parm"
  case "$model" in
    x|X|JSON) echo "$params/copter.parm,$x" ;;
    *) echo "$params/copter.parm" ;;
  esac
}
