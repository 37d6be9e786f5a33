"""The flight battery: a Li-ion/LiPo pack whose charge the rotors drain.

Current comes from rotor power: each rotor absorbs Q * omega = kQ * omega^3
of shaft power, divided by a motor+ESC efficiency (0.75) and the pack
voltage, plus 1.5 A for the avionics (flight controller, companion computer,
camera).  Voltage = cells * open-circuit voltage(state of charge) - I * R
(R = 0.02 ohm for a 6S 16 Ah pack).  ``remaining`` is the fraction of
capacity left, as PX4 reports it.  The ``battery-drop`` fault sets it to a
value at once (a failing cell, a wrong capacity setting).
"""

from __future__ import annotations

import bisect

# open-circuit voltage per cell against state of charge (a typical LiPo discharge curve)
_SOC = (0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.8, 0.9, 1.0)
_OCV = (3.30, 3.50, 3.60, 3.68, 3.73, 3.80, 3.90, 3.98, 4.07, 4.20)
EFFICIENCY = 0.75
AVIONICS_A = 1.5


class Battery:
    def __init__(self, capacity_mah: float = 16000.0, cells: int = 6, resistance: float = 0.02):
        self.capacity_as = capacity_mah * 3.6  # ampere-seconds
        self.cells = cells
        self.resistance = resistance
        self.remaining = 1.0
        self.current = AVIONICS_A
        self.voltage = self.cells * _ocv(1.0)
        self.consumed_mah = 0.0

    def update(self, shaft_power_w: float, dt: float) -> None:
        ocv = self.cells * _ocv(self.remaining)
        current = shaft_power_w / EFFICIENCY / max(ocv, 1.0) + AVIONICS_A
        self.current = current
        self.voltage = max(ocv - current * self.resistance, 0.0)
        used = current * dt
        self.consumed_mah += used / 3.6
        self.remaining = max(self.remaining - used / self.capacity_as, 0.0)

    @property
    def nominal_voltage(self) -> float:
        return self.cells * _ocv(1.0)

    def drop_to(self, remaining: float) -> None:
        self.remaining = min(max(remaining, 0.0), 1.0)


def _ocv(soc: float) -> float:
    soc = min(max(soc, 0.0), 1.0)
    i = min(max(bisect.bisect_right(_SOC, soc) - 1, 0), len(_SOC) - 2)
    f = (soc - _SOC[i]) / (_SOC[i + 1] - _SOC[i])
    return _OCV[i] + f * (_OCV[i + 1] - _OCV[i])
