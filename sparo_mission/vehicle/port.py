"""The vehicle port: what the executor needs from a vehicle, in ENU/FLU.

One implementation talks MAVLink through MAVSDK (the `mavsdk_link` package); the unit tests use a fake.
The port never resends on its own: a setpoint is sent once per `send()`, so a stalled
executor is visible to the autopilot (and to our watchdog) instead of being masked.
"""
from __future__ import annotations

from typing import Protocol

from sparo_mission.types import PreflightReport, Setpoint, VehicleState


class VehicleError(RuntimeError):
    """The vehicle or the link cannot do what was asked (no autopilot, command refused, not ready).
    The message is one clear line for the operator."""


class VehiclePort(Protocol):
    async def connect(self, url: str, timeout_s: float) -> None:
        """Connect, discover the autopilot, request every telemetry stream. Raises on failure."""

    async def close(self) -> None: ...

    @property
    def state(self) -> VehicleState:
        """Latest telemetry (only the newest value of each stream is kept)."""

    async def wait_ready(self, timeout_s: float) -> None:
        """Wait until the autopilot is armable (estimator, home, prearm), reporting what it waits for."""

    async def preflight(self) -> PreflightReport:
        """Link, health/prearm, estimator, battery, home, and the ArduPilot parameters we rely on."""

    async def arm(self) -> None: ...

    async def disarm(self) -> None: ...

    async def takeoff(self, altitude_m: float) -> None:
        """GUIDED takeoff to `altitude_m` above home (returns once commanded, not when reached)."""

    async def start_guided(self, first: Setpoint) -> None:
        """Send `first` and switch to GUIDED so setpoints are obeyed."""

    def send(self, setpoint: Setpoint) -> None:
        """Validate (finite, inside limits) and send one setpoint now. Raises ValueError if invalid."""

    async def hold(self) -> None:
        """Stop following setpoints and hold position (BRAKE)."""

    def hold_now(self) -> None:
        """Synchronous BRAKE, callable from any thread while the event loop is frozen (the
        watchdog thread's path). May block until the autopilot answers."""

    async def land(self) -> None: ...

    async def return_to_launch(self) -> None: ...

    def hover_throttle(self) -> float | None:
        """The throttle the link maps thrust_n with as hover (MOT_THST_HOVER, or use_hover_throttle's);
        None: this vehicle takes thrust in newtons, there is nothing to check."""

    def use_hover_throttle(self, throttle: float) -> None:
        """Map thrust_n with this hover throttle from now on (measured in a steady hover)."""
