"""The fixed-step loop: physics and controller at 400 Hz, MAVLink and the truth channel polled
every step, paced to real time (absolute deadlines), ``speedup`` times faster, or as fast as
possible (``max_speed``).

:class:`Simulator` is also the in-process API: build one (``mavlink=None`` for no socket at all),
call :meth:`Simulator.step` or :meth:`Simulator.run_for`, read :meth:`Simulator.truth_state`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from sparo_sim.autopilot import Autopilot, AutopilotOptions
from sparo_sim.faults import Faults
from sparo_sim.link import MavlinkLink
from sparo_sim.params import NAMES_4_8, ParamTable

LOOP_RATE_HZ = 400.0
TRUTH_POLL_EVERY_STEPS = 4  # 100 Hz is plenty for a request/response side channel


@dataclass
class SimConfig:
    mission: object = None  # path, mapping, or None for an empty world
    mavlink: tuple[str, tuple[str, int]] | None = ("out", ("127.0.0.1", 14540))  # ("out"|"in", (host, port))
    gcs: tuple[str, int] | None = None  # a ground station's address: a second MAVLink channel (link.py)
    truth_port: int | None = None
    truth_host: str = "127.0.0.1"
    payload_kg: float = 0.0
    wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_m_s: float = 0.0          # Gauss-Markov gusts per axis (physics.WindParams), seeded by `seed`
    gust_time_constant_s: float = 2.0
    faults: list[str] = field(default_factory=list)
    ekf_ready_s: float = 5.0
    seed: int = 0
    param_names: str = NAMES_4_8
    stream_default: bool = False
    # "vehicle": the local origin (= home) is where the vehicle's centre of mass rests at boot, as
    # ArduCopter's EKF origin, the ground rest_height_m (~0.117 m) below it (NED z = +0.117), the
    # same frame as the ArduPilot JSON backend's. "ground": the ground at z = 0 (before 2026-12-13).
    origin: str = "vehicle"
    events_log: str | None = None  # JSON Lines of gripper/collision events (sparo_sim.event_log)
    # RMS [m] of the autopilot's position-estimate error (sparo_sim.estimate; 0: flies on the truth).
    # The command line uses the value measured on ArduCopter 4.8's EKF3, in-process tests the truth.
    estimate_error_m: float = 0.0
    # ControllerParams.lean_shaping_speed of the emulated autopilot (1: ATC_INPUT_TC and ATC_ACC_P_MAX
    # as written). ArduCopter 4.8 SITL shapes its roll/pitch attitude target (ATTITUDE_TARGET) at
    # ~0.6 of that rate while its body follows the target as closely as ours does; 0.6 reproduces its
    # 10-degree attitude step and brings the approach RMS within 1.3x of the real code's, but makes
    # BRAKE's tail and a velocity step worse (README, "What still differs"): not the default until
    # the reason in ArduCopter's code is found.
    lean_shaping_speed: float = 1.0
    position_source: str = "rtk"   # sparo_sim.position_source.PROFILES: rtk, gps or extnav


def controller_params(params: ParamTable, base=None):
    """The controller's tuning from the vehicle parameters it shares with ArduCopter (on `base`'s
    other fields, default ArduCopter 4.8's)."""
    from dataclasses import replace

    from sparo_sim.controller import ControllerParams

    return replace(base if base is not None else ControllerParams(),
                   thrust_hover=params["MOT_THST_HOVER"], angle_max_deg=params["ATC_ANGLE_MAX"],
                   speed_max_xy_m_s=params["WP_SPD"], speed_max_up_m_s=params["WP_SPD_UP"],
                   speed_max_down_m_s=params["WP_SPD_DN"], accel_max_xy_m_s2=params["WP_ACC"])


def wind_params(fault: tuple[float, float, float, float, float]):
    """The physics' wind for a ``wind:`` fault (N, E, D, gust std, gust time constant)."""
    from sparo_sim.physics import WindParams

    n, e, d, std, tau = fault
    return WindParams(constant_ned_m_s=(n, e, d), gust_std_m_s=std, gust_time_constant_s=tau)


class Simulator:
    def __init__(self, config: SimConfig | None = None, *, physics=None, controller=None):
        from sparo_sim.controller import ControllerParams, CopterController
        from sparo_sim.physics import Physics, WindParams

        self.config = config = config or SimConfig()
        self.dt_s = 1.0 / LOOP_RATE_HZ
        self.faults = Faults()
        self.faults.rng.seed(config.seed)
        for spec in config.faults:
            self.faults.add(spec)
        if physics is None:
            if config.origin == "vehicle":
                make = Physics.from_mission_origin_at_rest
            elif config.origin == "ground":
                make = Physics.from_mission
            else:
                raise ValueError(f"origin must be 'vehicle' or 'ground', not {config.origin!r}")
            physics = make(config.mission or {}, payload_kg=config.payload_kg,
                           wind=WindParams(constant_ned_m_s=tuple(config.wind_ned_m_s),
                                           gust_std_m_s=config.gust_std_m_s,
                                           gust_time_constant_s=config.gust_time_constant_s), seed=config.seed)
        self.physics = physics
        self._base_wind = physics.wind_params   # what a cleared wind fault goes back to
        self._wind_fault = None
        # The vehicle starts standing on its feet at the local origin (= home), whatever the
        # mission's start_m: with origin "vehicle" its centre of mass is then at z = 0. Only the
        # vehicle is placed: a physics handed in keeps its battery and collision log.
        self.physics.reset((0.0, 0.0, 0.0), 0.0, new_flight=False)
        params = ParamTable(config.param_names)
        params.set("MOT_THST_HOVER", round(self.physics.frame.hover_thrust_fraction, 3))
        from sparo_sim.position_source import PROFILES
        source = PROFILES[config.position_source]          # KeyError: an unknown profile
        params.set("EK3_SRC1_POSXY", source.source_xy)
        params.set("EK3_SRC1_VELXY", source.source_xy)
        params.set("EK3_SRC1_POSZ", source.source_z)
        if controller is None:
            from dataclasses import replace

            base = replace(ControllerParams(), lean_shaping_speed=config.lean_shaping_speed)
            controller = CopterController(controller_params(params, base))
        self.controller = controller
        self._params_version = params.version
        self.link = None
        if config.mavlink is not None:
            direction, address = config.mavlink
            self.link = MavlinkLink(direction, address, self.faults, gcs=config.gcs)
        self.autopilot = Autopilot(self.link, params, AutopilotOptions(ekf_ready_s=config.ekf_ready_s,
                                                                       stream_default=config.stream_default,
                                                                       position_source=config.position_source),
                                   self.faults)
        self.truth = None
        if config.truth_port is not None:
            from sparo_sim.truth import TruthServer
            self.truth = TruthServer(self, config.truth_host, config.truth_port)
        self.events = None
        if config.events_log:
            from sparo_sim.event_log import EventLog
            self.events = EventLog(self.physics, config.events_log)
        from sparo_sim.estimate import EstimateError
        self.estimate = EstimateError(config.estimate_error_m, seed=config.seed)
        self.steps = 0
        self.speedup, self.max_speed = 1.0, False   # the pace of run(); set_pace() changes it at run time
        self._pace_changed = False
        # The pace's own account (truth channel `ping`), so a test can check the pacing on a busy
        # machine: sim time advanced = speedup x (wall time - wall time dropped by re-anchoring -
        # how far behind schedule it is now). slept: wall time spent waiting for the schedule.
        self.pace_lost_s = 0.0
        self.pace_lag_s = 0.0
        self.pace_slept_s = 0.0
        self.motor_fractions = (0.0,) * len(self.physics.frame.motors)

    # ------------------------------------------------------------------ one tick
    def step(self) -> None:
        ap, ph = self.autopilot, self.physics
        self.estimate.step(self.dt_s)
        state = self.estimate.apply(ph.state)     # the autopilot flies on its estimate, not the truth
        ph.gripper.fault_no_close = self.faults.gripper_no_close
        ph.gripper.fault_no_open = self.faults.gripper_no_open
        if self.faults.wind != self._wind_fault:
            self._wind_fault = self.faults.wind
            ph.set_wind(self._base_wind if self._wind_fault is None else wind_params(self._wind_fault))
        ap.handle_io(state, ph.battery)
        if ap.params.version != self._params_version:
            # ArduCopter reads its parameters live: a PARAM_SET (e.g. --configure-params raising
            # ATC_ANGLE_MAX or WP_ACC) changes the controller's limits from the next loop on
            self._params_version = ap.params.version
            self.controller.params = controller_params(ap.params, self.controller.params)
        target = ap.run(self.dt_s)
        if target is None:
            self.motor_fractions = (0.0,) * len(ph.frame.motors)
            self.controller.reset()
        else:
            self.motor_fractions = tuple(self.controller.update(self.dt_s, state, target))
        ap.motors_output(self.dt_s, self.motor_fractions, target,
                         None if target is None else self.controller.limit_throttle_lower)
        ph.step(self.dt_s, self.motor_fractions)
        self.steps += 1
        if self.events is not None:
            self.events.poll()
        if self.truth is not None and self.steps % TRUTH_POLL_EVERY_STEPS == 0:
            self.truth.poll()

    def run_for(self, sim_s: float) -> None:
        for _ in range(int(round(sim_s / self.dt_s))):
            self.step()

    def set_pace(self, speedup: float | None = None, max_speed: bool = False) -> None:
        """Change the pace of a running :meth:`run` (truth channel ``pace``): ``speedup`` x real
        time, or as fast as possible. E.g. a test or a benchmark whose client has gone lets the
        rest of the flight (a failsafe landing) run fast."""
        if speedup is not None and not speedup > 0.0:
            raise ValueError("speedup must be > 0")
        self.speedup = float(speedup) if speedup is not None else self.speedup
        self.max_speed = bool(max_speed)
        self._pace_changed = True

    def run(self, speedup: float = 1.0, max_speed: bool = False, should_stop=lambda: False) -> None:
        """Step until ``should_stop()``; paced at ``speedup`` x real time with absolute deadlines."""
        self.speedup, self.max_speed = speedup, max_speed
        period_s = self.dt_s / speedup
        wall0 = time.monotonic()
        n = 0
        while not should_stop():
            self.step()
            n += 1
            if self._pace_changed:
                self._pace_changed = False
                period_s, max_speed = self.dt_s / self.speedup, self.max_speed
                wall0, n = time.monotonic(), 0
            if max_speed:
                self.pace_lag_s = 0.0
                continue
            delay_s = wall0 + n * period_s - time.monotonic()
            self.pace_lag_s = max(0.0, -delay_s)
            if delay_s > 0.0:
                time.sleep(delay_s)
                self.pace_slept_s += delay_s
            elif delay_s < -0.25:
                # Far behind (machine overloaded, process stopped): re-anchor instead of bursting.
                wall0 = time.monotonic() - n * period_s
                self.pace_lost_s += -delay_s
                self.pace_lag_s = 0.0

    def close(self) -> None:
        if self.link is not None:
            self.link.close()
        if self.truth is not None:
            self.truth.close()
        if self.events is not None:
            self.events.close()

    # ------------------------------------------------------------------ in-process helpers
    def inject_fault(self, spec: str) -> None:
        self.faults.add(spec, now_s=self.physics.time_s)

    def truth_state(self) -> dict:
        from sparo_sim.truth import physics_truth

        ph, ap = self.physics, self.autopilot
        truth = {"time_s": ph.state.time_s, **physics_truth(ph)}
        truth["battery"]["reported_voltage_v"] = ap.reported_voltage_v()
        truth.update({
            "armed": ap.armed, "mode": ap.mode.name if ap.mode else None, "mode_number": ap.mode_number,
            "land_complete": ap.land_complete, "ekf_ready": ap.ekf_ready,
            "guided_submode": getattr(ap.mode, "submode", None),
            "motor_fractions": list(self.motor_fractions),
            "failsafe": {"gcs": ap.gcs_failsafe.active, "battery_level": ap.battery_failsafe.level},
            "home_ned_m": list(ap.home_ned_m),
            "setpoints": ap.setpoint_stats(),
            "statustexts": [{"time_s": t, "severity": sev, "text": txt} for t, sev, txt in ap.statustexts[-50:]],
            "faults": self.faults.describe(),
            "link": None if self.link is None else self.link.info(),
            "extnav": ap.extnav.info(ap.now_s),
        })
        return truth
