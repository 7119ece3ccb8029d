"""`sparo-mission survey` against the simulated ArduCopter over real MAVLink (MAVSDK): the anchor
it writes is the true tip (the physics' own, beside the one from the true pose) plus the radius, of
a vehicle hovering tilted into the wind with its nose turned; a plain GPS fix is refused before any
sample; and a hovering vehicle keeps hovering after the survey has gone (no GCS failsafe)."""
from __future__ import annotations

import json
import math
import shutil
import threading
import time

import pytest

from helpers.missions import MISSIONS
from helpers.sim import MavClient, take_off_with_pymavlink, wait_truth
from sparo_mission import cli
from sparo_mission.frames import ned_to_enu, point_body_to_world, quat_frd_ned_to_flu_enu
from sparo_mission.mission import load
from sparo_sim._mavlink import mavlink as M
from sparo_sim.truth import SimProcess, free_udp_port

POSITION_AND_YAW = 0b100111111000      # SET_POSITION_TARGET_LOCAL_NED: position and yaw only
HOVER_ENU_M = (1.0, -0.5, 1.9)
YAW_NED_DEG = 30.0


def _truth_recorder(sim, stop: threading.Event, out: list):
    def run():
        while not stop.wait(0.05):
            try:
                out.append((time.monotonic(), sim.truth.state()))
            except Exception:   # noqa: BLE001 - a missed truth sample is no failure
                pass
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def _hover_at(gcs: MavClient, sim, enu_m, yaw_ned_deg: float) -> None:
    east, north, up = enu_m
    for _ in range(60):                # 6 s of position targets at 10 Hz, then it holds there
        gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, POSITION_AND_YAW, north,
                                                   east, -up, 0, 0, 0, 0, 0, 0, math.radians(yaw_ned_deg), 0)
        time.sleep(0.1)
    wait_truth(sim, lambda s: math.dist(s["pos_enu_m"], enu_m) < 0.1 and math.hypot(*s["vel_ned_m_s"]) < 0.02,
               10.0, "hovering at the survey point")


def test_a_hovering_tilted_vehicle_surveys_its_true_tip_and_keeps_hovering(tmp_path, capsys):
    mission_path = tmp_path / "branch.yaml"
    shutil.copy(MISSIONS / "branch.yaml", mission_path)
    original = mission_path.read_text()
    mission = load(mission_path)
    tip_offset = mission.gripper.tip_offset_m
    gcs_port = free_udp_port()
    # the estimate is the truth (--estimate-error 0): what telemetry says is where the physics is;
    # 4 m/s of wind from the south-west tilts the vehicle by several degrees
    with SimProcess(mission_path, ekf_ready_s=1.0,
                    args=["--gcs", f"127.0.0.1:{gcs_port}", "--estimate-error", "0", "--wind", "3,2,0"]) as sim:
        gcs = MavClient(gcs_port)
        try:
            take_off_with_pymavlink(sim, gcs, alt_m=1.5)
            _hover_at(gcs, sim, HOVER_ENU_M, YAW_NED_DEG)
            # the frame is home's, and home is where the vehicle armed (the wind had moved it a few mm)
            gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
            home_msg = gcs.wait("HOME_POSITION", 2.0)
            home_enu = ned_to_enu((home_msg.x, home_msg.y, home_msg.z))
            stop, truth = threading.Event(), []
            recorder = _truth_recorder(sim, stop, truth)
            t0 = time.monotonic()
            code = cli.main(["survey", str(mission_path), "--target", "branch-1", "--connect", sim.mavsdk_url,
                             "--window-s", "2"])
            t1 = time.monotonic()
            stop.set()
            recorder.join()
            out = capsys.readouterr()
            assert code == 0, out.err
            # the survey never flew the vehicle: it is where it was, still in the air after the survey
            # link has gone (ArduCopter's GCS failsafe lands 2 s after the heartbeats it watches stop)
            time.sleep(3.0)
            after = sim.truth.state()
            assert after["armed"] and after["mode"] == "GUIDED" and math.dist(after["pos_enu_m"], HOVER_ENU_M) < 0.1
        finally:
            gcs.close()

    record = json.loads((tmp_path / "branch.survey.jsonl").read_text().splitlines()[-1])
    assert record["outcome"] == "written" and record["vehicle_state"] == "armed, in the air"
    assert record["n"] >= 40 and record["max_deviation_m"] < 0.01
    # the true tip over the survey's window: the physics' own, and the true pose's p + R r_tip
    window = [s for t, s in truth if t0 + 1.5 < t < t1 - 0.3]
    assert len(window) >= 10
    tilt_deg = max(math.degrees(math.hypot(s["roll_rad"], s["pitch_rad"])) for s in window)
    assert tilt_deg > 3.0, "the wind should tilt the vehicle"
    physics_tip = [sum(ned_to_enu(s["tip_pos_ned_m"])[i] for s in window) / len(window) - home_enu[i]
                   for i in range(3)]
    pose_tip = [sum(point_body_to_world(s["pos_enu_m"], quat_frd_ned_to_flu_enu(tuple(s["quat_wxyz"])),
                                        tip_offset)[i] for s in window) / len(window) - home_enu[i] for i in range(3)]
    assert record["home_ned_m"] == pytest.approx([home_msg.x, home_msg.y, home_msg.z], abs=0.001)
    assert math.dist(physics_tip, pose_tip) < 0.002
    assert math.dist(record["tip_m"], physics_tip) < 0.005, (record["tip_m"], physics_tip)
    # a tilted vehicle's tip is not straight above it: the horizontal offset is R(q)'s doing
    lean_m = math.dist(record["tip_m"][:2], record["vehicle_m"][:2])
    assert lean_m > 0.18 * math.sin(math.radians(3.0)) * 0.8
    # the anchor: the branch's axis, its radius (2 cm) above the tip, written into the file
    anchor = load(mission_path).targets[0].anchor_m
    assert anchor == pytest.approx(tuple(record["anchor_m"]), abs=1e-9)
    assert anchor == pytest.approx((physics_tip[0], physics_tip[1], physics_tip[2] + 0.02), abs=0.005)
    changed = [(a, b) for a, b in zip(original.splitlines(), mission_path.read_text().splitlines()) if a != b]
    assert len(changed) == 1 and "anchor_m: [2.0, 0.5, 2.5]" in changed[0][0]
    assert (tmp_path / "branch.yaml.bak").read_text() == original
    assert f"anchor  [{anchor[0]:.3f}, {anchor[1]:.3f}, {anchor[2]:.3f}] m" in out.out


def test_a_plain_gps_fix_is_refused_naming_the_source_and_its_accuracy(tmp_path, capsys):
    mission_path = tmp_path / "branch.yaml"
    shutil.copy(MISSIONS / "branch.yaml", mission_path)
    original = mission_path.read_text()
    with SimProcess(mission_path, ekf_ready_s=1.0, args=["--position-source", "gps"]) as sim:
        code = cli.main(["survey", str(mission_path), "--target", "branch-1", "--connect", sim.mavsdk_url])
    err = capsys.readouterr().err
    assert code == 3
    [line] = [x for x in err.splitlines() if x.startswith("sparo-mission: ")]
    assert "survey refused: position source GPS (EK3_SRC1_POSXY 3)" in line
    assert "fix 3D, h_acc 1.500 m" in line and "<= 0.020 m" in line
    assert mission_path.read_text() == original and not (tmp_path / "branch.yaml.bak").exists()
    record = json.loads((tmp_path / "branch.survey.jsonl").read_text())
    assert record["outcome"] == "refused" and "h_acc 1.500 m" in record["reason"]


def test_an_unknown_target_or_a_bad_option_is_invalid_input_before_connecting(tmp_path, capsys):
    mission_path = tmp_path / "branch.yaml"
    shutil.copy(MISSIONS / "branch.yaml", mission_path)
    # nothing listens on this URL: a connection attempt would take 30 s and end in exit 3
    url = f"udpin://127.0.0.1:{free_udp_port()}"
    assert cli.main(["survey", str(mission_path), "--target", "oak", "--connect", url]) == 2
    assert "--target: no target named 'oak' (targets: branch-1)" in capsys.readouterr().err
    assert cli.main(["survey", str(mission_path), "--target", "branch-1", "--connect", url, "--window-s", "0"]) == 2
    assert "--window-s 0: must be between 0.5 and 60 s" in capsys.readouterr().err
    assert not (tmp_path / "branch.survey.jsonl").exists()
