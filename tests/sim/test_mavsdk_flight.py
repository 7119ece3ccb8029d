"""MAVSDK 4 itself against the simulated ArduCopter: a flight narrative, as ArduPilot's autotests.

Connect, discover, arming refused until the estimator is ready, take off, offboard (GUIDED),
100 Hz PVA setpoints north, body-rate yaw, land, disarm; then the GCS failsafe.
"""

from __future__ import annotations

import asyncio
import math
import time

from mavsdk import ComponentType, Configuration
from mavsdk.asyncio import Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.offboard import (AccelerationNed, AttitudeRate, OffboardAsync, PositionNedYaw,
                                             VelocityNedYaw)
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from sparo_sim.truth import SimProcess

from helpers.sim import wait_truth

SETPOINT_RATE_HZ = 100.0


async def wait_until(sim, predicate, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while True:
        st = await asyncio.to_thread(sim.truth.state)
        if predicate(st):
            return st
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout_s} s (mode={st['mode']} armed={st['armed']} "
                                 f"pos_ned={[round(v, 2) for v in st['pos_ned_m']]})")
        await asyncio.sleep(0.05)


async def stream_pva(offboard, north_m: float, down_m: float, duration_s: float) -> None:
    """PVA setpoints on an absolute 100 Hz schedule (no drift), as the application streams them."""
    period_s = 1.0 / SETPOINT_RATE_HZ
    t0 = time.monotonic()
    for i in range(int(duration_s * SETPOINT_RATE_HZ)):
        await offboard.set_position_velocity_acceleration_ned(
            PositionNedYaw(north_m, 0.0, down_m, 0.0), VelocityNedYaw(0.0, 0.0, 0.0, 0.0), AccelerationNed(0.0, 0.0, 0.0))
        await asyncio.sleep(max(0.0, t0 + (i + 1) * period_s - time.monotonic()))


async def test_mavsdk_flight_narrative(mission_path):
    with SimProcess(mission_path, ekf_ready_s=4.0) as sim:
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)) as mavsdk:
            await mavsdk.add_any_connection(sim.mavsdk_url)
            system = await mavsdk.first_autopilot(timeout_s=10.0)
            assert system is not None, "MAVSDK did not discover the autopilot"
            action, offboard = ActionAsync(system), OffboardAsync(system)
            telemetry = TelemetryAsync(system)
            texts = []

            async def collect_texts():
                async for t in telemetry.subscribe_status_text():
                    texts.append(t.text)
            text_task = asyncio.ensure_future(collect_texts())

            # Arming is refused (with the PreArm reason) until the simulated estimator is ready.
            try:
                await action.arm()
                raise AssertionError("armed before the estimator was ready")
            except ActionError:
                pass
            await asyncio.sleep(0.3)
            assert any(t.startswith("PreArm:") for t in texts), texts
            await telemetry.set_rate_health(2.0)
            await wait_until(sim, lambda s: s["ekf_ready"], 6.0, "estimator ready")
            for _ in range(60):
                if (await telemetry.health()).is_armable:
                    break
                await asyncio.sleep(0.1)
            assert (await telemetry.health()).is_armable

            # Arm (STABILIZE), take off (MAVSDK switches to GUIDED, sends NAV_TAKEOFF).
            await action.arm()
            await action.set_takeoff_altitude(2.0)
            await action.takeoff()
            st = await wait_until(sim, lambda s: -s["pos_ned_m"][2] > 1.85, 10.0, "climbed to 2 m")
            assert st["mode"] == "GUIDED" and st["armed"]

            # Offboard: the first setpoint, then start (DO_SET_MODE GUIDED), then 100 Hz PVA north.
            await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -2.0, 0.0))
            await offboard.start()
            assert await offboard.is_active()
            count0 = sim.truth.state()["setpoints"]["count"]
            await stream_pva(offboard, 1.5, -2.0, 4.0)
            st = sim.truth.state()
            assert st["pos_ned_m"][0] > 1.2, st["pos_ned_m"]  # north setpoint moved it north
            assert abs(st["pos_ned_m"][1]) < 0.2 and abs(st["pos_ned_m"][2] + 2.0) < 0.3
            assert st["setpoints"]["count"] - count0 >= 380  # 100 Hz ours + MAVSDK's 20 Hz resend

            # Body-rate setpoints (SET_ATTITUDE_TARGET mask 128; thrust 0.5 = hold altitude): yaw at 30 deg/s.
            for _ in range(50):
                await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 30.0, 0.5))
                await asyncio.sleep(0.01)
            yaw_samples = []
            for _ in range(20):
                await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 30.0, 0.5))
                s = await asyncio.to_thread(sim.truth.state)
                yaw_samples.append((s["time_s"], s["yaw_rad"]))
                await asyncio.sleep(0.1)
            unwrapped = [yaw_samples[0][1]]
            for (_, prev), (_, cur) in zip(yaw_samples, yaw_samples[1:]):
                unwrapped.append(unwrapped[-1] + math.remainder(cur - prev, 2 * math.pi))
            rate_deg_s = math.degrees((unwrapped[-1] - unwrapped[0]) / (yaw_samples[-1][0] - yaw_samples[0][0]))
            assert 27.0 <= rate_deg_s <= 33.0, rate_deg_s
            assert abs(s["pos_ned_m"][2] + 2.0) < 0.4  # altitude held by the climb-rate reading of thrust

            # Hold, land, disarm.
            await offboard.set_position_ned(PositionNedYaw(1.5, 0.0, -2.0, 0.0))
            await offboard.stop()  # MAVSDK sends BRAKE
            assert sim.truth.state()["mode"] == "BRAKE"
            await action.land()
            st = await wait_until(sim, lambda s: not s["armed"], 15.0, "landed and disarmed")
            assert st["mode"] == "LAND" and st["pos_ned_m"][2] > -0.3
            text_task.cancel()


async def test_gcs_failsafe_when_named_gcs_heartbeats_stop(mission_path):
    with SimProcess(mission_path, ekf_ready_s=1.0) as sim:
        async with Mavsdk(Configuration.create_manual(245, 190, True)) as mavsdk:
            await mavsdk.add_any_connection(sim.mavsdk_url)
            system = await mavsdk.first_autopilot(timeout_s=10.0)
            params = ParamAsync(system)
            await params.set_param_int("MAV_GCS_SYSID", 245)
            await params.set_param_int("FS_GCS_ENABLE", 1)  # RTL
            await params.set_param_float("FS_GCS_TIMEOUT", 2.0)
            await wait_until(sim, lambda s: s["ekf_ready"], 5.0, "estimator ready")
            action = ActionAsync(system)
            await action.arm()
            await action.set_takeoff_altitude(3.0)
            await action.takeoff()
            await wait_until(sim, lambda s: -s["pos_ned_m"][2] > 2.8, 10.0, "climbed")
        # MAVSDK destroyed: its heartbeats stop.
        t_lost = sim.truth.state()["time_s"]
        st = wait_truth(sim, lambda s: s["mode"] == "RTL", 6.0, "GCS failsafe RTL")
        # FS_GCS_TIMEOUT (2 s) after the last heartbeat, which was up to 1 s before t_lost.
        assert 1.0 <= st["time_s"] - t_lost <= 3.5
        assert st["failsafe"]["gcs"]
        assert any(t["text"] == "GCS Failsafe" for t in st["statustexts"])
