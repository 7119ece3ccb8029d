"""MavsdkLink against the simulated ArduCopter, through real MAVLink (MAVSDK <-> UDP <-> sparo-sim).

Each test starts `sparo-sim` as a subprocess on free loopback ports and reads the simulator's true
state over its truth channel, so a frame mistake in the link cannot cancel itself out: the
simulator works in NED, the link speaks ENU, and the assertions compare against the truth.
Flights read as narratives: connect, get ready, arm, take off, fly, land.
"""
from __future__ import annotations

import asyncio
import math
import threading
import time

import pytest

from sparo_mission import frames
from sparo_mission.execution.streamer import SetpointStreamer
from sparo_mission.execution.watchdog import Watchdog
from sparo_mission.mission.config import SafetySettings, VehicleLimits
from sparo_mission.types import PositionTarget, RateThrustTarget
from sparo_mission.vehicle.mavsdk_link import MavsdkLink
from sparo_mission.vehicle.setpoint_check import geofence_around
from sparo_mission.vehicle.port import VehicleError

sparo_sim_truth = pytest.importorskip("sparo_sim.truth")
SimProcess = sparo_sim_truth.SimProcess

LIMITS = VehicleLimits()
SAFETY = SafetySettings()
FENCE = geofence_around([(0.0, 0.0, 3.0)], margin_m=5.0)
TAKEOFF_ALT_M = 1.5

# Parameters the simulator does not have at all (see the report): preflight names them, and
# nothing can set them.
SIM_MISSING_PARAMS = {"param BATT_MONITOR"}


class Flight:
    """One simulator + one link, and the small helpers the narratives need."""

    def __init__(self, sim, link: MavsdkLink):
        self.sim = sim
        self.link = link
        self._truth_lock = threading.Lock()   # TruthClient is one socket: one request at a time

    def truth_sync(self) -> dict:
        with self._truth_lock:
            return self.sim.truth.state()

    async def truth(self) -> dict:
        return await asyncio.to_thread(self.truth_sync)

    async def inject(self, spec: str) -> None:
        def inject():
            with self._truth_lock:
                self.sim.truth.inject(spec)
        await asyncio.to_thread(inject)

    async def until_truth(self, predicate, timeout_s: float, what: str) -> dict:
        deadline = time.monotonic() + timeout_s
        while True:
            st = await self.truth()
            if predicate(st):
                return st
            if time.monotonic() > deadline:
                raise AssertionError(f"{what}: not within {timeout_s} s; truth mode={st['mode']} armed={st['armed']} "
                                     f"pos_enu={st['pos_enu_m']}")
            await asyncio.sleep(0.05)

    async def until(self, predicate, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(f"{what}: not within {timeout_s} s; link state {self.link.state}")
            await asyncio.sleep(0.02)

    async def ready_and_configured(self) -> None:
        await self.link.wait_ready(30.0)
        await self.link.configure_parameters()
        report = await self.link.preflight()
        assert {c.name for c in report.failures()} <= SIM_MISSING_PARAMS, report.failures()

    async def take_off(self) -> None:
        await self.ready_and_configured()
        await self.link.arm()
        await self.link.takeoff(TAKEOFF_ALT_M)
        await self.until_truth(lambda s: s["pos_enu_m"][2] > TAKEOFF_ALT_M - 0.1, 20.0, "takeoff altitude")
        await asyncio.sleep(1.0)  # settle

    def hover_here(self) -> PositionTarget:
        st = self.link.state
        return PositionTarget(p_m=st.p_m, yaw_rad=st.yaw_rad)

    async def land_and_disarm(self) -> None:
        await self.link.land()
        await self.until_truth(lambda s: s["mode"] == "LAND", 3.0, "LAND mode")
        await self.until_truth(lambda s: s["land_complete"], 30.0, "landed")
        if self.link.state.armed:
            await self.link.disarm()
        await self.until_truth(lambda s: not s["armed"], 5.0, "disarmed")


@pytest.fixture
async def flight(request):
    args = getattr(request, "param", [])  # extra sparo-sim arguments (indirect parametrisation)
    sim = SimProcess(None, ekf_ready_s=1.0, args=args)
    sim.start()
    link = MavsdkLink(LIMITS, SAFETY, geofence_m=FENCE, on_status=print)
    try:
        await link.connect(sim.mavsdk_url, 15.0)
        yield Flight(sim, link)
    finally:
        try:
            await link.close()
        finally:
            sim.stop()


# ------------------------------------------------------------------------------------------------

async def test_connect_streams_ready_and_preflight(flight):
    link = flight.link
    # Streams were requested: LOCAL_POSITION_NED arrives at ~50 Hz (ArduCopter sends nothing unasked).
    stamps = set()
    t_end = time.monotonic() + 1.0
    while time.monotonic() < t_end:
        stamps.add(link.state.stamp_s)
        await asyncio.sleep(0.005)
    # (sampled every 5 ms by this loop: on a busy CPU it samples fewer; unrequested streams give none
    # here and a few Hz on ArduCopter, so 10 still tells a requested stream from a missing one)
    assert len(stamps) >= 10, f"only {len(stamps)} position updates in 1 s"
    assert link.state.link_ok and link.state.link_age_s < 0.2

    await link.wait_ready(30.0)
    state, truth = link.state, await flight.truth()
    assert state.armable and state.home_set and state.mode == "STABILIZE" and not state.armed
    assert state.p_m == pytest.approx(truth["pos_enu_m"], abs=0.05)
    # yaw: the simulator's NED yaw, converted, is our ENU yaw
    assert frames.wrap_pi(state.yaw_rad - frames.yaw_ned_to_enu(truth["yaw_rad"])) == pytest.approx(0.0, abs=0.02)

    # Preflight reads the parameters and names each wrong one with its value and the expectation.
    report = await link.preflight()
    failed = {c.name: c.detail for c in report.failures()}
    for name in ("param GUID_OPTIONS", "param FS_GCS_ENABLE", "param MAV_GCS_SYSID"):
        assert name in failed, f"{name} not reported: {failed}"
    assert "GUID_OPTIONS = 0" in failed["param GUID_OPTIONS"] and "bit 3" in failed["param GUID_OPTIONS"]
    assert "MAV_GCS_SYSID = 255" in failed["param MAV_GCS_SYSID"] and "expected 1" in failed["param MAV_GCS_SYSID"]
    assert link.params["MOT_THST_HOVER"] == pytest.approx(link.hover_throttle())
    for ok_name in ("link", "prearm", "estimator", "home", "battery"):
        assert ok_name not in failed, failed

    # configure_parameters only on request; afterwards only what the simulator lacks remains.
    changes = await link.configure_parameters()
    assert any(c.startswith("GUID_OPTIONS 0 -> 8") for c in changes), changes
    report = await link.preflight()
    assert {c.name for c in report.failures()} <= SIM_MISSING_PARAMS, report.failures()


@pytest.mark.parametrize("flight", [["--param-names", "legacy"]], indirect=True, ids=["legacy-names"])
async def test_preflight_reads_pre_4_8_parameter_names(flight):
    link = flight.link
    await link.wait_ready(30.0)
    report = await link.preflight()
    names = {c.name for c in report.checks}
    assert "param SYSID_MYGCS" in names and "param MAV_GCS_SYSID" not in names
    changes = await link.configure_parameters()
    assert "SYSID_MYGCS 255 -> 1" in changes
    assert link.params["SYSID_MYGCS"] == 1
    report = await link.preflight()
    assert {c.name for c in report.failures()} <= SIM_MISSING_PARAMS, report.failures()


async def test_fly_north_yaw_brake_land(flight):
    link = flight.link
    await flight.take_off()
    state, truth = link.state, await flight.truth()
    assert state.armed and state.in_air and state.mode == "GUIDED"
    assert state.p_m[2] == pytest.approx(truth["pos_enu_m"][2], abs=0.1)

    streamer = SetpointStreamer(link)
    start = flight.hover_here()
    await link.start_guided(start)
    streamer.set_source(lambda t: start)
    streamer.start()
    try:
        # 1 m north = ENU +y = NED +x, at 0.5 m/s
        x0, y0, z0 = start.p_m

        def north(t_s: float) -> PositionTarget:
            d = min(1.0, 0.5 * t_s)
            return PositionTarget(p_m=(x0, y0 + d, z0), v_m_s=(0.0, 0.5 if d < 1.0 else 0.0, 0.0), yaw_rad=start.yaw_rad)

        truth0 = await flight.truth()
        streamer.set_source(north)
        # until it has arrived (simulated time, not a wall-clock sleep: a busy CPU slows the simulator)
        x_ned0 = truth0["pos_ned_m"][0]
        truth1 = await flight.until_truth(
            lambda s: abs(s["pos_ned_m"][0] - x_ned0 - 1.0) < 0.05 and abs(s["vel_ned_m_s"][0]) < 0.05, 20.0,
            "arrived 1 m north")
        moved_ned = [b - a for a, b in zip(truth0["pos_ned_m"], truth1["pos_ned_m"])]
        assert moved_ned[0] == pytest.approx(1.0, abs=0.15), f"north (NED x) moved {moved_ned}"
        assert abs(moved_ned[1]) < 0.15 and abs(moved_ned[2]) < 0.15, moved_ned
        assert link.state.p_m[1] == pytest.approx(y0 + 1.0, abs=0.15)

        # A positive ENU yaw rate turns the nose counter-clockwise (seen from above): NED yaw decreases.
        yaw_enu0 = link.state.yaw_rad
        yaw_ned0 = truth1["yaw_rad"]
        hover = RateThrustTarget(w_rad_s=(0.0, 0.0, 0.5), thrust_n=LIMITS.hover_thrust_n)
        streamer.set_source(lambda t: hover)
        # about a radian of turn (2 s of simulated time at 0.5 rad/s), however slow the machine
        await flight.until_truth(lambda s: abs(frames.wrap_pi(s["yaw_rad"] - yaw_ned0)) > 1.0, 20.0, "turned 1 rad")
        after_turn = flight.hover_here()
        streamer.set_source(lambda t: after_turn)
        truth2 = await flight.truth()
        turned_ned = frames.wrap_pi(truth2["yaw_rad"] - yaw_ned0)
        assert -1.3 < turned_ned < -0.7, f"NED yaw changed {math.degrees(turned_ned):.0f} deg (expected about -57)"
        turned_enu = frames.wrap_pi(link.state.yaw_rad - yaw_enu0)
        assert 0.7 < turned_enu < 1.3, f"ENU yaw changed {math.degrees(turned_enu):.0f} deg"
        assert abs(truth2["pos_enu_m"][2] - z0) < 0.5, "normalised hover thrust did not hold altitude"
        await asyncio.sleep(1.5)

        # Yaw *rate* with a held position (what yaw-open does): counter-clockwise again, in place,
        # through +-180 deg more than once (unwrapped from the wrapped telemetry).
        here = flight.hover_here()
        unwrapper = frames.YawUnwrapper(link.state.yaw_rad)
        truth3 = await flight.truth()
        streamer.set_source(lambda t: PositionTarget(p_m=here.p_m, yaw_rad=None, yaw_rate_rad_s=math.radians(90.0)))
        # a full turn (4 s of simulated time at 90 deg/s), however slow the machine; the rate itself
        # from the simulator's clock
        t_sim0 = truth3["time_s"]
        t_end = time.monotonic() + 30.0
        spun_deg = 0.0
        while time.monotonic() < t_end and spun_deg < 360.0:
            unwrapper.update(link.state.yaw_rad)
            spun_deg = math.degrees(unwrapper.value_rad - frames.wrap_pi(here.yaw_rad))
            await asyncio.sleep(0.02)
        truth_spun = await flight.truth()
        after_spin = flight.hover_here()
        streamer.set_source(lambda t: after_spin)
        truth4 = await flight.truth()
        assert spun_deg >= 360.0, f"yaw-rate target turned only {spun_deg:.0f} deg in 30 s at 90 deg/s"
        rate_deg_s = spun_deg / (truth_spun["time_s"] - t_sim0)
        assert 70.0 < rate_deg_s < 110.0, f"yaw rate {rate_deg_s:.0f} deg/s (simulated time), commanded 90"
        drift_m = math.dist(truth3["pos_enu_m"], truth4["pos_enu_m"])
        assert drift_m < 0.2, f"position not held while yawing: moved {drift_m:.2f} m"
        await asyncio.sleep(1.0)

        stats = streamer.stats()
        timing = link.send_timing()
        print(f"\nstreamer at the simulator: {stats.summary()}")
        print(f"send(): p50 {timing.p50_s * 1e6:.0f} us, p99 {timing.p99_s * 1e6:.0f} us, max {timing.max_s * 1e6:.0f} us")
        # a 100 Hz stream (a broken or 50 Hz one is far off); the p99 is a benchmark figure
        assert stats.period_p50_s == pytest.approx(0.010, abs=0.004)
    finally:
        await streamer.stop()

    # hold = BRAKE, seen by the simulator and in our state
    await link.hold()
    await flight.until_truth(lambda s: s["mode"] == "BRAKE", 2.0, "BRAKE")
    assert link.state.mode == "BRAKE" and not link.state.mode_external
    await link.return_to_launch()
    await flight.until_truth(lambda s: s["mode"] == "RTL", 3.0, "RTL")
    await flight.until(lambda: link.state.mode == "RTL", 3.0, "RTL in state.mode")
    assert not link.state.mode_external
    await flight.land_and_disarm()
    assert not link.state.armed


async def test_pilot_mode_change_shows_in_state(flight):
    link = flight.link
    await link.wait_ready(30.0)
    changes = []
    link.add_mode_listener(lambda old, new, external: changes.append((old, new, external)))
    await flight.inject("mode:LOITER")
    await flight.until(lambda: link.state.mode == "LOITER", 3.0, "LOITER in state.mode")
    assert link.state.mode_external
    await asyncio.sleep(0.05)
    assert changes[-1] == ("STABILIZE", "LOITER", True)
    # our own mode command is not "external", and takes the flag back
    await link.hold()
    assert link.state.mode == "BRAKE" and not link.state.mode_external
    await asyncio.sleep(0.05)
    assert changes[-1] == ("LOITER", "BRAKE", False)


async def test_link_loss_and_recovery(flight):
    link = flight.link
    await link.wait_ready(30.0)
    assert link.state.link_ok
    t_cut = time.monotonic()
    await flight.inject("cut:4")
    await flight.until(lambda: not link.state.link_ok, 2.5, "link_ok False during a cut")
    detected_s = time.monotonic() - t_cut
    print(f"\nlink loss detected after {detected_s:.2f} s")
    await flight.until(lambda: link.state.link_ok, 10.0, "link_ok True after the cut")
    # MAVSDK saw the link drop (3 s without heartbeat) and come back: streams requested again
    await flight.until(lambda: link.reconnects >= 1, 5.0, "reconnect noticed")
    stamp = link.state.stamp_s
    await asyncio.sleep(0.3)
    assert link.state.stamp_s > stamp, "telemetry not flowing after the reconnect"


async def test_close_waits_for_calls_still_inside_mavsdk(flight):
    """Mavsdk.destroy() with a plugin call still running aborts the process ("Mavsdk is being
    destroyed while things it handed out are still alive"): seen in the fault campaign when the
    mission ended just as the link came back and the stream requests were in flight. close()
    lets every call on the link's pool finish first, even one whose task was cancelled."""
    link = flight.link
    await link.wait_ready(30.0)
    call = asyncio.ensure_future(link._blocking(time.sleep, 0.6))
    await asyncio.sleep(0.05)
    call.cancel()
    await flight.inject("cut:4")
    await flight.until(lambda: link.reconnects >= 1, 15.0, "reconnect noticed")
    await link.close()   # the reconnect's stream requests may be in flight: an abort here kills the test run
    with pytest.raises(VehicleError, match="not connected"):
        await link._blocking(time.sleep, 0.0)


async def test_close_joins_a_cancelled_call_before_destroying(flight):
    link = flight.link
    await link.wait_ready(30.0)
    done = []
    call = asyncio.ensure_future(link._blocking(lambda: (time.sleep(0.6), done.append(1))))
    await asyncio.sleep(0.05)
    call.cancel()
    t0 = time.monotonic()
    await link.close()
    assert done == [1] and time.monotonic() - t0 >= 0.5


async def test_commands_fail_with_a_clear_error(flight):
    link = flight.link
    await link.wait_ready(30.0)
    await flight.inject("arm-refuse:Throttle too high")
    with pytest.raises(VehicleError, match="arm"):
        await link.arm()
    assert not link.state.armed


async def test_gcs_failsafe_lands_when_this_process_goes_silent(flight):
    """After configure_parameters, the autopilot's GCS failsafe watches *our* heartbeats: when
    MAVSDK goes away (the process died), the simulated ArduCopter lands by itself."""
    link = flight.link
    await flight.take_off()
    assert link.params["FS_GCS_ENABLE"] != 0 and link.params["MAV_GCS_SYSID"] == link.sysid
    timeout_s = link.params["FS_GCS_TIMEOUT"]
    await link.start_guided(flight.hover_here())
    t_silent = time.monotonic()
    await link.close()  # no more heartbeats from sysid 1
    st = await flight.until_truth(lambda s: s["mode"] == "LAND", timeout_s + 2.0, "GCS failsafe LAND")
    assert st["failsafe"]["gcs"]
    elapsed_s = time.monotonic() - t_silent
    print(f"\nGCS failsafe: LAND {elapsed_s:.1f} s after our last heartbeat (FS_GCS_TIMEOUT {timeout_s:g} s)")
    assert timeout_s - 1.0 <= elapsed_s <= timeout_s + 2.0


def _watch_for_brake(flight: Flight, stop: threading.Event, seen: list) -> None:
    """Thread: poll the truth until the simulator is in BRAKE; record when (monotonic)."""
    while not stop.is_set():
        try:
            st = flight.truth_sync()
        except Exception:
            continue
        if st["mode"] == "BRAKE":
            seen.append(time.monotonic())
            return
        time.sleep(0.005)


STALL_LIMIT_S = 1.0


async def _stream_with_watchdog(flight: Flight):
    """Stream a hover with the graded watchdog; its hold setpoint is a position hold here."""
    link = flight.link
    hover = flight.hover_here()
    streamer = SetpointStreamer(link)
    watchdog = Watchdog(streamer, link, setpoint_timeout_s=SAFETY.setpoint_timeout_s, stall_limit_s=STALL_LIMIT_S,
                        hold_setpoint=lambda: hover)
    await link.start_guided(hover)
    streamer.set_source(lambda t: hover)
    streamer.start()
    watchdog.start()
    await asyncio.sleep(1.0)
    assert not watchdog.late and not watchdog.fired.is_set()
    return streamer, watchdog


async def test_watchdog_holds_a_short_stall_and_brakes_a_long_one(flight):
    """Over real MAVLink to the simulator: a frozen loop for 0.6 s is held (setpoints from the
    watchdog's thread keep the vehicle in GUIDED, on its position); the streaming task dead for
    longer than the stall limit ends in BRAKE; a loop frozen past the limit brakes from the thread."""
    link = flight.link
    await flight.take_off()

    # 1) the loop freezes for 0.6 s: held from the thread, resumed, never BRAKE
    streamer, watchdog = await _stream_with_watchdog(flight)
    before = (await flight.truth())["link"]["packets_in"]
    time.sleep(0.6)                      # the event loop is frozen: no asyncio task runs
    await asyncio.sleep(0.3)
    truth = await flight.truth()
    await watchdog.stop()
    await streamer.stop()
    assert truth["mode"] == "GUIDED" and not watchdog.fired.is_set() and watchdog.late_episodes == 1
    assert watchdog.holds_sent >= 3, "the thread did not hold during the freeze"
    assert truth["link"]["packets_in"] - before >= 30 + 3   # our own stream + the thread's holds

    # 2) the streaming task dies: held, then BRAKE at the stall limit
    streamer, watchdog = await _stream_with_watchdog(flight)
    stop, seen = threading.Event(), []
    watcher = threading.Thread(target=_watch_for_brake, args=(flight, stop, seen), daemon=True)
    watcher.start()
    try:
        streamer.task.cancel()
        await asyncio.wait_for(watchdog.fired.wait(), STALL_LIMIT_S + 1.0)
        await asyncio.to_thread(watcher.join, 3.0)
    finally:
        stop.set()
        await watchdog.stop()
        await streamer.stop()
    assert seen, "the simulator never went to BRAKE"
    reaction_s = seen[0] - streamer.last_sent_s
    print(f"\nwatchdog, task killed: last setpoint -> simulator in BRAKE {reaction_s * 1e3:.0f} ms "
          f"(stall limit {STALL_LIMIT_S:g} s)")
    # never before the limit; the upper bound catches a watchdog that does not brake, with room
    # for a busy CPU (the reaction time itself is a benchmark figure: bench/bench_timing.py)
    assert STALL_LIMIT_S <= reaction_s <= STALL_LIMIT_S + 0.5
    assert link.state.mode == "BRAKE" and not link.state.mode_external     # ours, not a pilot
    # Nothing resends behind our back (MAVSDK's offboard plugin would send 20 setpoints a second):
    # with the stream dead and the vehicle in BRAKE, the simulator hears little more than our heartbeat.
    before = (await flight.truth())["link"]["packets_in"]
    await asyncio.sleep(2.0)
    after = (await flight.truth())["link"]["packets_in"]
    # our heartbeats (4 Hz + MAVSDK's 1 Hz) are ~10 in 2 s, a window shifted by a busy CPU catches
    # one more; a resend behind our back would be 20 a second (40 here)
    assert after - before <= 15, f"{after - before} packets in 2 s with the stream dead"

    # 3) the loop freezes past the limit: the thread commands BRAKE while the loop is blocked
    streamer, watchdog = await _stream_with_watchdog(flight)
    await flight.until_truth(lambda s: s["mode"] == "GUIDED", 2.0, "GUIDED again")
    stop, seen = threading.Event(), []
    watcher = threading.Thread(target=_watch_for_brake, args=(flight, stop, seen), daemon=True)
    watcher.start()
    try:
        time.sleep(STALL_LIMIT_S + 0.4)
        t_thaw = time.monotonic()
        await asyncio.wait_for(watchdog.fired.wait(), 2.0)
        await asyncio.to_thread(watcher.join, 3.0)
    finally:
        stop.set()
        await watchdog.stop()
        await streamer.stop()
    assert seen and seen[0] < t_thaw, "BRAKE only came after the loop thawed: the thread path did not work"
    reaction_s = seen[0] - streamer.last_sent_s
    print(f"watchdog, loop frozen: last setpoint -> simulator in BRAKE {reaction_s * 1e3:.0f} ms")
    # never before the limit; the upper bound catches a watchdog that does not brake, with room
    # for a busy CPU (the reaction time itself is a benchmark figure: bench/bench_timing.py)
    assert STALL_LIMIT_S <= reaction_s <= STALL_LIMIT_S + 0.5
    assert link.state.mode == "BRAKE" and not link.state.mode_external

    await flight.land_and_disarm()


# ------------------------------------------------------------------------------------------------
# Connection forms and failures

async def test_connect_with_udpout_to_a_listening_vehicle():
    with SimProcess(None, ekf_ready_s=1.0, udp_in=True) as sim:
        assert sim.mavsdk_url.startswith("udpout://")
        link = MavsdkLink(LIMITS, SAFETY, geofence_m=FENCE, on_status=None)
        try:
            await link.connect(sim.mavsdk_url, 15.0)
            await link.wait_ready(30.0)
            assert link.state.link_ok and link.state.mode == "STABILIZE"
        finally:
            await link.close()


async def test_no_autopilot_is_a_clear_error():
    link = MavsdkLink(LIMITS, SAFETY, geofence_m=FENCE, on_status=None)
    port = sparo_sim_truth.free_udp_port()
    t0 = time.monotonic()
    with pytest.raises(VehicleError, match=r"no autopilot heartbeat on udpin://127\.0\.0\.1:\d+ within 1 s"):
        await link.connect(f"udpin://127.0.0.1:{port}", 1.0)
    assert time.monotonic() - t0 < 3.0
    with pytest.raises(VehicleError, match="not connected"):
        link.send(PositionTarget(p_m=(0.0, 0.0, 1.0)))


async def test_malformed_url_is_a_clear_error():
    link = MavsdkLink(LIMITS, SAFETY, geofence_m=FENCE, on_status=None)
    with pytest.raises(VehicleError, match="cannot open connection 'udpin://:14540'"):
        await link.connect("udpin://:14540", 1.0)


async def test_link_records_a_tlog_readable_by_pymavlink(tmp_path):
    """`tlog_path` relays the link through the recorder: the capture holds both directions."""
    from pymavlink import mavutil

    from sparo_mission.mission import load
    from sparo_mission.vehicle.mavsdk_link import MavsdkLink
    from sparo_sim.truth import SimProcess

    path = tmp_path / "flight.tlog"
    with SimProcess(ekf_ready_s=0.5) as sim:
        link = MavsdkLink.for_mission(load(), tlog_path=path, on_status=None)
        await link.connect(sim.mavsdk_url, timeout_s=15)
        try:
            await asyncio.sleep(2.0)
        finally:
            await link.close()
    assert link.tlog_stats.from_vehicle > 10 and link.tlog_stats.to_vehicle > 0
    conn = mavutil.mavlink_connection(str(path))
    seen = set()
    ours = []
    while (msg := conn.recv_match()) is not None:
        seen.add((msg.get_type(), msg.get_srcComponent()))
        if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == link.sysid:
            ours.append(msg._timestamp)
    assert ("HEARTBEAT", 1) in seen                    # the autopilot (compid 1) ...
    assert ("LOCAL_POSITION_NED", 1) in seen           # ... streaming what the link asked for
    assert ("HEARTBEAT", link.compid) in seen          # and our own side of the link
    # MAVSDK's 1 Hz and ours at HEARTBEAT_HZ (ArduCopter's GCS failsafe counts only heartbeats):
    # once connected, no gap anywhere near FS_GCS_TIMEOUT (the last second of the capture)
    last = [t for t in ours if t > ours[-1] - 1.0]
    assert link.heartbeats_sent >= 6 and len(last) >= 4
    assert max(b - a for a, b in zip(last, last[1:])) < 0.4
