"""The ArduPilot parameters the link reads (once, in preflight) and, only when the operator asks,
sets to what sparo-mission requires (`required_params.table()`).

Reading is one PARAM_REQUEST_LIST: it also tells which of the 4.8 and pre-4.8 names this vehicle
has, where single reads of a missing name would time out. MOT_THST_HOVER is kept apart: the link
needs it to convert thrust_n into ArduCopter's normalised thrust.
"""
from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable
from typing import Any

from mavsdk.plugins.param import Param, ParamError

from sparo_mission.vehicle import required_params
from sparo_mission.vehicle.mavsdk_link.readiness import shipped_values
from sparo_mission.vehicle.port import VehicleError

_log = logging.getLogger(__name__)

REBOOT_PARAMS = ("VISO_TYPE", "GPS1_TYPE", "GPS_TYPE")   # read by ArduPilot at boot only


def _hover_norm(value: float | None) -> float | None:
    """MOT_THST_HOVER if it is a usable fraction of full thrust, else None."""
    return float(value) if value is not None and 0.0 < value < 1.0 else None


class ParameterStore:
    def __init__(self, gcs_sysid: int, on_status: Callable[[str], None], mocap: bool = False) -> None:
        self.sysid = gcs_sysid
        self.mocap = mocap                          # the motion-capture parameters are required too
        self._status = on_status
        self.plugin: Param | None = None            # set while connected (attach)
        self._call: Callable[..., Awaitable[Any]] | None = None   # runs a blocking plugin call
        self.params: dict[str, float] = {}          # name -> value, as read from the vehicle
        self._is_int: dict[str, bool] = {}
        self.thrust_hover_norm: float | None = None  # MOT_THST_HOVER (None until read)

    def attach(self, plugin: Param, call: Callable[..., Awaitable[Any]]) -> None:
        """Use `plugin` (MAVSDK's blocking Param) through `call` (the link's call pool)."""
        self.plugin, self._call = plugin, call

    def detach(self) -> None:
        self.plugin = self._call = None

    async def _plugin(self, method: str, *args):
        if self.plugin is None or self._call is None:
            raise VehicleError(f"parameters: not connected ({method})")
        return await self._call(getattr(self.plugin, method), *args)

    async def read_all(self) -> dict[str, float]:
        """Read every parameter once (falls back to the few we need, one by one)."""
        try:
            all_params = await asyncio.wait_for(self._plugin("get_all_params"), timeout=60.0)
        except (ParamError, asyncio.TimeoutError) as exc:
            _log.warning("reading all parameters failed (%s); reading the few we need one by one", exc)
            await self._read_one_by_one()
        else:
            for p in all_params.int_params:
                self.params[p.name] = p.value
                self._is_int[p.name] = True
            for p in all_params.float_params:
                self.params[p.name] = p.value
                self._is_int[p.name] = False
        self.thrust_hover_norm = _hover_norm(self.params.get("MOT_THST_HOVER"))
        return self.params

    async def read(self, names: tuple[str, ...]) -> dict[str, float]:
        """Read just these parameters, one by one (a survey needs two, not the ~1,300 of a full list).
        A name the vehicle does not have is left out."""
        for name in names:
            value, is_int = await self._get(name)
            if value is not None:
                self.params[name] = value
                self._is_int[name] = is_int
        return {name: self.params[name] for name in names if name in self.params}

    async def _read_one_by_one(self) -> None:
        names = (*required_params.names_to_read(self.sysid, mocap=self.mocap), "MOT_THST_HOVER")
        for name in names:
            value, is_int = await self._get(name)
            if value is not None:
                self.params[name] = value
                self._is_int[name] = is_int

    async def _get(self, name: str) -> tuple[float | None, bool]:
        try:
            return float(await self._plugin("get_param_float", name)), False
        except ParamError as exc:
            if exc.result.name != "WRONG_TYPE":
                return None, False
        try:
            return float(await self._plugin("get_param_int", name)), True
        except ParamError:
            return None, False

    async def refresh_hover_thrust(self) -> float | None:
        """Re-read MOT_THST_HOVER (ArduCopter learns it in flight with MOT_HOVER_LEARN)."""
        value, _is_int = await self._get("MOT_THST_HOVER")
        if _hover_norm(value) is not None:
            self.params["MOT_THST_HOVER"] = value
            self.thrust_hover_norm = value
        return self.thrust_hover_norm

    async def configure(self) -> list[str]:
        """Set every required parameter preflight finds wrong to the value of
        `required_params.table()` (what sitl/params/sparo-arducopter*.parm ship), in the naming
        and unit the vehicle has. If a value still fails because it depends on another one
        (BATT_CRT_VOLT must be below BATT_LOW_VOLT), the other required ones are brought to the
        shipped values too. Returns one line per change ("NAME old -> new"); parameters the
        vehicle does not have cannot be set and stay failed checks."""
        if not self.params:
            await self.read_all()
        changes: list[str] = []
        for round_ in ("failing", "all"):
            wrong = {line.split(" ", 1)[0].rstrip(":")
                     for line in required_params.check_params(self.params, gcs_sysid=self.sysid,
                                                              mocap=self.mocap)}
            if not wrong & set(self.params):
                break
            for name, value in shipped_values(self.params, self.sysid, self.mocap):
                if round_ == "failing" and name not in wrong:
                    continue
                if abs(self.params[name] - value) <= 1e-6 * max(1.0, abs(value)):
                    continue
                changes.append(await self._set(name, value))
        if self.mocap and any(c.split(" ", 1)[0] in REBOOT_PARAMS for c in changes):
            self._status("VISO_TYPE / GPS1_TYPE changed: they act only after a reboot of the autopilot")
        return changes

    async def _set(self, name: str, value: float) -> str:
        try:
            if self._is_int.get(name, False):
                await self._plugin("set_param_int", name, int(round(value)))
            else:
                await self._plugin("set_param_float", name, float(value))
        except ParamError as exc:
            raise VehicleError(f"setting {name} = {value:g} failed: {exc.result.name}") from exc
        change = f"{name} {self.params[name]:g} -> {value:g}"
        self.params[name] = value
        self._status(f"parameter {change}")
        return change
