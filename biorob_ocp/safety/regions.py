"""The body regions a contact may meet and their limits, from ISO/TS 15066:2016, Annex A (power and
force limiting; the table is ``body_regions.csv`` in this package).

A contact is modelled as the standard does: the region's effective mass ``m_H`` behind a spring
``k`` met by the robot's reflected mass ``m_R``; the two share the reduced mass
``mu = (1/m_H + 1/m_R)^-1``. The energy the region may take is ``F_max^2 / (2 k)``, so a point of the
robot moving at ``v`` may meet it while ``v <= F_max / sqrt(mu k)`` (eqs A.4-A.6 of the standard).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from enum import Enum
from importlib.resources import files

import numpy as np


class ContactKind(Enum):
    """A transient contact (the region can recoil: twice the quasi-static limits) or a quasi-static
    one (the region is clamped)."""

    TRANSIENT = "transient"
    QUASI_STATIC = "quasi-static"


@dataclass(frozen=True)
class BodyRegion:
    """One body region of the standard's table."""

    name: str
    description: str
    force: float  # [N] permissible quasi-static force
    pressure: float  # [N/cm^2] the least permissible quasi-static pressure of its body locations
    stiffness: float  # [N/m] the body's spring constant
    mass: float  # [kg] the region's effective mass m_H
    transient: bool  # whether a transient contact is permissible at all

    def force_limit(self, kind: ContactKind) -> float:
        """The permissible peak force [N] of a contact of ``kind``."""
        return 2.0 * self.force if kind is ContactKind.TRANSIENT else self.force

    def energy_limit(self, kind: ContactKind) -> float:
        """The energy [J] the region may take, ``F_max^2 / (2 k)``."""
        return self.force_limit(kind) ** 2 / (2.0 * self.stiffness)

    def reduced_mass(self, robot_mass):
        """``mu = (1/m_H + 1/m_R)^-1`` [kg] for the robot's reflected mass ``m_R`` [kg]."""
        return 1.0 / (1.0 / self.mass + 1.0 / np.asarray(robot_mass, dtype=float))

    def speed_limit(self, kind: ContactKind, robot_mass):
        """The highest speed [m/s] at which a point of reflected mass ``m_R`` may meet the region,
        ``F_max / sqrt(mu k)``."""
        return self.force_limit(kind) / np.sqrt(self.reduced_mass(robot_mass) * self.stiffness)


def _read() -> dict[str, BodyRegion]:
    lines = files(__package__).joinpath("body_regions.csv").read_text().splitlines()
    rows = csv.DictReader(line for line in lines if not line.startswith("#"))
    return {
        row["region"]: BodyRegion(
            row["region"],
            row["description"],
            float(row["force_n"]),
            float(row["pressure_n_per_cm2"]),
            1e3 * float(row["spring_n_per_mm"]),
            float(row["mass_kg"]),
            row["transient"] == "yes",
        )
        for row in rows
    }


REGIONS: dict[str, BodyRegion] = _read()
