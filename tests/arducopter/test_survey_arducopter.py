"""`sparo-mission survey` on ArduCopter 4.8's own code (plain SITL, its physics and EKF3), the
vehicle disarmed on the ground: the surveyed tip is the pose a second, independent MAVLink client
reads (SERIAL1, pymavlink) plus R(q) r_tip, within a few millimetres; a 1.5 m GPS is refused naming
the source and its accuracy, and nothing is written."""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from acsitl import ROOT
from helpers.processes import stop_group

from sparo_mission.frames import ned_to_enu, point_body_to_world, quat_frd_ned_to_flu_enu
from sparo_mission.mission import load

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

INSTANCE = 12
URL = f"udpin://127.0.0.1:{14550 + 10 * INSTANCE}"


@contextmanager
def _sitl(binary: Path, run_dir: Path, position_source: str, gcs_port: int | None = None):
    cmd = ["bash", str(ROOT / "sitl" / "run_arducopter.sh"), str(binary), "--udp", "--instance", str(INSTANCE),
           "--wipe", "--position-source", position_source]
    cmd += ["--gcs", f"127.0.0.1:{gcs_port}"] if gcs_port else []
    env = {**os.environ, "SPARO_SITL_RUN_DIR": str(run_dir)}
    with open(run_dir / "sitl.log", "wb") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True, env=env)
        try:
            yield
        finally:
            stop_group(proc)


def _survey(mission: Path, *extra: str) -> subprocess.Popen:
    exe = Path(sys.executable).parent / "sparo-mission"
    return subprocess.Popen([str(exe), "survey", str(mission), "--target", "branch-1", "--connect", URL, *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_surveyed_tip_is_the_pose_an_independent_client_reads(arducopter, tmp_path):
    mission = tmp_path / "branch.yaml"
    shutil.copy(ROOT / "missions" / "branch.yaml", mission)
    tip_offset = load(mission).gripper.tip_offset_m
    gcs_port = _free_udp_port()
    with _sitl(arducopter, tmp_path, "rtk", gcs_port):
        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=250, dialect="ardupilotmega")
        assert gcs.wait_heartbeat(timeout=60.0) is not None
        for msg_id in (31, 32, 242):    # ATTITUDE_QUATERNION, LOCAL_POSITION_NED, HOME_POSITION at 20 Hz
            gcs.mav.command_long_send(1, 1, 511, 0, msg_id, 50_000, 0, 0, 0, 0, 0)
        # the first survey after boot: its EKF3 still settles (the samples stray ~1 cm, later ones < 1 mm)
        survey = _survey(mission, "--dry")
        poses, q, home = [], None, None
        while survey.poll() is None:
            msg = gcs.recv_match(type=["ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "HOME_POSITION"],
                                 blocking=True, timeout=0.5)
            if msg is None:
                continue
            if msg.get_type() == "ATTITUDE_QUATERNION":
                q = (msg.q1, msg.q2, msg.q3, msg.q4)
            elif msg.get_type() == "HOME_POSITION":
                home = (msg.x, msg.y, msg.z)
            elif q is not None and home is not None:
                p_enu = ned_to_enu((msg.x - home[0], msg.y - home[1], msg.z - home[2]))
                poses.append((time.monotonic(), point_body_to_world(p_enu, quat_frd_ned_to_flu_enu(q), tip_offset)))
        out, err = survey.communicate()
        gcs.close()
    assert survey.returncode == 0, out + err
    record = json.loads((tmp_path / "branch.survey.jsonl").read_text())
    assert record["outcome"] == "shown" and record["vehicle_state"] == "disarmed"
    assert record["n"] >= 100 and record["max_deviation_m"] < 0.02 and record["rate_hz"] > 40
    assert "fix RTK fixed, h_acc 0.010 m" in record["position_source"]
    # the vehicle stands still: the independent client's last seconds are the survey's window
    t_end = poses[-1][0]
    window = [tip for t, tip in poses if t_end - 3.5 < t < t_end - 0.3]
    expected = [sum(tip[i] for tip in window) / len(window) for i in range(3)]
    assert math.dist(record["tip_m"], expected) < 0.005, (record["tip_m"], expected)
    # level on the ground: the tip 0.18 m above the vehicle, give or take its few degrees of lean
    assert abs(record["tip_m"][2] - record["vehicle_m"][2] - 0.18) < 0.005
    assert record["anchor_m"][2] == round(record["tip_m"][2] + 0.02, 3)
    assert mission.read_text() == (ROOT / "missions" / "branch.yaml").read_text()    # --dry


def test_a_coarse_gps_is_refused_and_nothing_written(arducopter, tmp_path):
    mission = tmp_path / "branch.yaml"
    shutil.copy(ROOT / "missions" / "branch.yaml", mission)
    with _sitl(arducopter, tmp_path, "gps"):
        survey = _survey(mission)
        out, err = survey.communicate(timeout=200)
    assert survey.returncode == 3, out + err
    [line] = [x for x in err.splitlines() if x.startswith("sparo-mission: ")]
    assert "survey refused: position source GPS (EK3_SRC1_POSXY 3): fix RTK fixed, h_acc 1.500 m" in line
    assert "1.500 m is coarser than the perch tolerance; the perch needs <= 0.020 m" in line
    assert mission.read_text() == (ROOT / "missions" / "branch.yaml").read_text()
    assert not (tmp_path / "branch.yaml.bak").exists()
