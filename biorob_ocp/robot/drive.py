"""The drive limits (eq 3), one definition for the planner and the simulator, joint side."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class DriveLimits:
    """``margin`` times a robot's drive limits, shape (n,) unless said: torque [Nm] (the torque
    and the current limit), motor rate [rad/s], supply voltage [V, scalar], the voltage model
    ``u = ohm tau_m + emf dtheta`` [V/Nm, V s/rad], and the spring deflection [rad] the drive
    may wind up (the closed loop overshoots a plan at the full limit)."""

    torque: np.ndarray
    rate: np.ndarray
    voltage: float
    ohm: np.ndarray
    emf: np.ndarray
    deflection: np.ndarray

    @staticmethod
    def of(robot, margin: float) -> DriveLimits:
        scale = robot.gear_ratio * robot.torque_constant  # Nm per A, joint side
        return DriveLimits(
            margin * np.minimum(robot.max_torque, scale * robot.max_current),
            margin * robot.max_joint_speed,
            margin * robot.supply_voltage,
            robot.resistance / scale,
            robot.speed_constant * robot.gear_ratio,
            margin * robot.max_deflection,
        )

    def voltage_of(self, tau_m, dtheta):
        """Terminal voltage [V] at torque ``tau_m`` [Nm] and motor rate ``dtheta`` [rad/s]."""
        symbolic = isinstance(tau_m, (ca.SX, ca.MX)) or isinstance(dtheta, (ca.SX, ca.MX))
        ohm, emf = (ca.DM(self.ohm), ca.DM(self.emf)) if symbolic else (self.ohm, self.emf)
        return ohm * tau_m + emf * dtheta

    def torque_range(self, dtheta):
        """The torque [Nm] the drive can deliver at motor rate ``dtheta`` [rad/s]: the torque and
        current limit, and the voltage left after the back-EMF. Numpy or CasADi."""
        symbolic = isinstance(dtheta, (ca.SX, ca.MX))
        fmin, fmax = (ca.fmin, ca.fmax) if symbolic else (np.minimum, np.maximum)
        torque, ohm = (ca.DM(self.torque), ca.DM(self.ohm)) if symbolic else (self.torque, self.ohm)
        emf = self.voltage_of(0.0 * dtheta, dtheta)
        return fmax(-torque, (-self.voltage - emf) / ohm), fmin(torque, (self.voltage - emf) / ohm)
