"""A 4S LiPo with voltage sag, fed by the motors' power: hover costs ~300 W, perched idle ~15 W.

Electrical power = induced (momentum-theory) power of each rotor / figure of merit / motor+ESC
efficiency + avionics. Momentum theory for one rotor of disc area A: ``P = T^1.5 / sqrt(2 rho A)``.
For the paper's 2.3 kg vehicle on 10-inch props that is ~290 W in hover (~20 A at 14.8 V, ~15 min
on 5.2 Ah); perched with the motors idle only the avionics (flight controller + onboard computer,
the paper's vehicle carried an Intel NUC) draw, which is why dwelling on a perch saves energy
(paper I: hover "consumes the most power").

Voltage: open-circuit voltage from a per-cell state-of-charge curve, minus ``I R`` sag; the current
solves ``P = (V_oc - I R) I``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

AIR_DENSITY_KG_M3 = 1.225

# Per-cell open-circuit voltage vs state of charge (typical LiPo), piecewise linear.
_CELL_OCV_CURVE = ((0.0, 3.30), (0.05, 3.50), (0.10, 3.65), (0.20, 3.72), (0.50, 3.82),
                   (0.80, 3.98), (0.95, 4.12), (1.0, 4.20))


@dataclass(frozen=True)
class BatteryParams:
    cells: int = 4
    capacity_mah: float = 5200.0
    internal_resistance_ohm: float = 0.02  # whole pack
    avionics_power_w: float = 15.0
    motor_efficiency: float = 0.80          # motor + ESC, electrical -> shaft
    rotor_figure_of_merit: float = 0.65     # shaft -> ideal induced power
    prop_radius_m: float = 0.127
    initial_remaining_pct: float = 100.0


def _cell_ocv(soc: float) -> float:
    soc = min(max(soc, 0.0), 1.0)
    for (s0, v0), (s1, v1) in zip(_CELL_OCV_CURVE, _CELL_OCV_CURVE[1:]):
        if soc <= s1:
            return v0 + (v1 - v0) * (soc - s0) / (s1 - s0)
    return _CELL_OCV_CURVE[-1][1]


class Battery:
    """Read ``voltage_v``, ``current_a``, ``remaining_pct``, ``consumed_mah``, ``power_w``."""

    def __init__(self, params: BatteryParams = BatteryParams()) -> None:
        self.params = params
        disc_area_m2 = math.pi * params.prop_radius_m ** 2
        self._induced_k = 1.0 / math.sqrt(2.0 * AIR_DENSITY_KG_M3 * disc_area_m2)
        self.reset()

    def reset(self, remaining_pct: float | None = None) -> None:
        pct = self.params.initial_remaining_pct if remaining_pct is None else remaining_pct
        self.consumed_mah = self.params.capacity_mah * (1.0 - pct / 100.0)
        self.current_a = 0.0
        self.power_w = self.params.avionics_power_w
        self.voltage_v = self.open_circuit_voltage_v

    @property
    def remaining_pct(self) -> float:
        return max(0.0, 100.0 * (1.0 - self.consumed_mah / self.params.capacity_mah))

    @property
    def open_circuit_voltage_v(self) -> float:
        return self.params.cells * _cell_ocv(self.remaining_pct / 100.0)

    def electrical_power_w(self, thrusts_n) -> float:
        p = self.params
        induced = 0.0
        for t in thrusts_n:
            if t > 0.0:
                induced += t * math.sqrt(t)
        shaft_w = induced * self._induced_k / p.rotor_figure_of_merit
        return shaft_w / p.motor_efficiency + p.avionics_power_w

    def step(self, dt_s: float, thrusts_n) -> None:
        power = self.electrical_power_w(thrusts_n)
        v_oc = self.open_circuit_voltage_v
        r = self.params.internal_resistance_ohm
        disc = v_oc * v_oc - 4.0 * r * power
        if disc > 0.0:
            current = (v_oc - math.sqrt(disc)) / (2.0 * r)
        else:  # demand beyond what the pack can deliver: cap at the maximum-power point
            current = v_oc / (2.0 * r)
        self.power_w = power
        self.current_a = current
        self.voltage_v = max(0.0, v_oc - current * r)
        self.consumed_mah += current * dt_s * (1000.0 / 3600.0)
