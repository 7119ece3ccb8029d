"""The simulated ArduCopter in tests: a raw pymavlink ground station (for what MAVSDK hides), waits
on the simulator's true state, and the in-process simulator stepped faster than real time."""

from __future__ import annotations

import time

import sparo_sim._mavlink  # noqa: F401  (MAVLINK20=1 before pymavlink's mavutil loads)
from pymavlink import mavutil

from sparo_sim import modes
from sparo_sim._mavlink import mavlink
from sparo_sim.runner import SimConfig, Simulator

CLIENT_SYSID = 255  # a ground station, as QGC / MAVProxy
CLIENT_COMPID = 190


class MavClient:
    """A bare pymavlink ground station (sysid 255) listening where the simulator sends."""

    def __init__(self, port: int):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=CLIENT_SYSID,
                                               source_component=CLIENT_COMPID, dialect="ardupilotmega")
        self.mav = self.conn.mav
        self.backlog: list = []
        self.wait("HEARTBEAT", timeout_s=5.0)

    def close(self) -> None:
        self.conn.close()

    def wait(self, msg_type, timeout_s: float = 2.0, condition=None):
        """The next message of that type (and condition); others are kept for later waits,
        because ArduPilot sends e.g. the STATUSTEXT with a reason before the COMMAND_ACK."""
        for i, msg in enumerate(self.backlog):
            if msg.get_type() == msg_type and (condition is None or condition(msg)):
                del self.backlog[: i + 1]
                return msg
        self.backlog.clear()
        deadline = time.monotonic() + timeout_s
        while (remaining := deadline - time.monotonic()) > 0:
            msg = self.conn.recv_match(blocking=True, timeout=remaining)
            if msg is None:
                continue
            if msg.get_type() == msg_type and (condition is None or condition(msg)):
                return msg
            self.backlog.append(msg)
            del self.backlog[:-500]
        raise TimeoutError(f"no {msg_type} within {timeout_s} s")

    def heartbeat(self) -> None:
        self.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def command(self, command: int, *params, timeout_s: float = 2.0):
        self.backlog.clear()
        p = (list(params) + [0.0] * 7)[:7]
        self.mav.command_long_send(1, 1, command, 0, *p)
        return self.wait("COMMAND_ACK", timeout_s, condition=lambda m: m.command == command)

    def set_mode(self, mode_number: int) -> int:
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                            mode_number).result

    def arm(self, force: bool = False) -> int:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196 if force else 0).result

    def disarm(self, force: bool = False) -> int:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0).result

    def collect(self, duration_s: float) -> list:
        self.backlog.clear()
        out, deadline = [], time.monotonic() + duration_s
        while (remaining := deadline - time.monotonic()) > 0:
            msg = self.conn.recv_match(blocking=True, timeout=remaining)
            if msg is not None:
                out.append(msg)
        return out


def wait_truth(sim, predicate, timeout_s: float, what: str = "condition"):
    try:
        return sim.truth.wait_for(predicate, timeout_s)
    except TimeoutError as exc:
        raise AssertionError(f"{what}: {exc}") from None


def take_off_with_pymavlink(sim, mav: MavClient, alt_m: float = 2.0) -> None:
    wait_truth(sim, lambda s: s["ekf_ready"], 5.0, "estimator ready")
    assert mav.set_mode(4) == mavlink.MAV_RESULT_ACCEPTED
    assert mav.arm() == mavlink.MAV_RESULT_ACCEPTED
    ack = mav.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    wait_truth(sim, lambda s: -s["pos_ned_m"][2] > alt_m - 0.15, 10.0, "takeoff altitude")


# -- the simulator in process (no sockets), stepped by its own clock ----------------------------------
def make_sim(mission, **kw) -> Simulator:
    return Simulator(SimConfig(mission=str(mission), mavlink=None, ekf_ready_s=0.0, **kw))


def take_off(sim: Simulator, alt_m: float = 2.0) -> None:
    ap = sim.autopilot
    sim.run_for(0.05)
    assert ap.set_mode(modes.GUIDED)
    assert ap.arm(forced=False) == 0
    assert ap.mode.do_user_takeoff(alt_m)
    sim.run_for(6.0)          # arming delay 2 s, spool-up and throttle slew ~1 s, climb ~1.5 s (as 4.8)
    assert ap.armed and not ap.land_complete


def fly(sim: Simulator, seconds: float, each_0_1_s=None) -> None:
    """Run ``seconds``, calling ``each_0_1_s()`` every 0.1 s (a 10 Hz setpoint stream)."""
    for _ in range(int(round(seconds * 10))):
        if each_0_1_s is not None:
            each_0_1_s()
        sim.run_for(0.1)


def texts(sim) -> list[str]:
    return [t for _, _, t in sim.autopilot.statustexts]


def paced_window(sim, seconds: float) -> tuple[float, float, float]:
    """(sim time advanced, wall time, wall time the schedule was kept) over `seconds`: the wall time
    less what the simulator's pace dropped (re-anchoring when far behind) and its lag behind
    schedule, by its own account (truth `ping`). A busy CPU makes the simulator fall behind, which
    its account shows; a broken pace does not add up."""
    a, wa = sim.truth.ping(), time.monotonic()
    time.sleep(seconds)
    b, wb = sim.truth.ping(), time.monotonic()
    wall = wb - wa
    kept = wall - (b["pace"]["lost_s"] - a["pace"]["lost_s"]) - (b["pace"]["lag_s"] - a["pace"]["lag_s"])
    return b["time_s"] - a["time_s"], wall, kept
