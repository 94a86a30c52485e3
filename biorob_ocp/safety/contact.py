"""What a person would meet at a point of the arm: the point's velocity, the arm's reflected mass in
the direction it moves, and the energy a contact could receive (ISO/TS 15066's two-body model,
with the energy the springs hold counted as Lens and von Stryk count it for the BioRob).

**Reflected mass.** At a point p(q) moving at ``v = J dq``, the arm's mass felt along ``u = v/|v|``
is ``m_R = 1 / (u^T J M^-1 J^T u)`` with the *link-side* mass matrix M (payload included while
carried). The springs decouple the motors: a contact is over before a spring has deflected enough
to pass the rotors' reflected inertia (gear ratio squared times theirs) on to the links, so the
rotors are not in M. The rigid arm (rotors on the links) is heavier in every direction.

**Energy.** What a contact at the point could receive: ``mu v^2 / 2`` of the motion, plus what the
springs that move the point hold beyond holding the arm against gravity (the Bregman gap
``U(delta) - U(delta_g) - tau_g (delta - delta_g)`` per spring, ``delta_g`` the deflection that
holds q at rest): a spring wound up by an acceleration can unload into the contact. Limit:
``F_max^2 / (2 k)``. With no spring energy this is the speed limit ``v <= F_max / sqrt(mu k)``.

Points are named by a joint (its origin) or ``tip``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from biorob_ocp.common.compile import over_rows
from biorob_ocp.robot.model import RobotModel
from biorob_ocp.safety.regions import BodyRegion, ContactKind

TIP = "tip"


def point_names(robot: RobotModel) -> tuple[str, ...]:
    """The points a contact may be checked at: each joint's origin, by its name, and the tip."""
    return (*robot.joint_names, TIP)


def point_index(robot: RobotModel, name: str) -> int:
    """The column of ``name`` among the chain's points (:meth:`~biorob_ocp.robot.symbolic.SymbolicModel.chain`)."""
    return point_names(robot).index(name)


@lru_cache(maxsize=32)
def contact_terms(robot: RobotModel, points: tuple[int, ...]) -> ca.Function:
    """``(x, payload) -> (v, mobility, spring_energy)`` at the chain points ``points`` (k of them,
    one mass matrix shared): their velocities [m/s] (3k), ``J M^-1 J^T`` [1/kg] (3 x 3 each,
    column-major, 9k) and the energy of the springs that move each (the joints before it) beyond
    holding the arm against gravity [J] (k); x = (q, dq, theta, dtheta) (4n), payload [kg]."""
    n, sym = robot.n, robot.symbolic
    x, payload = ca.SX.sym("x", 4 * n), ca.SX.sym("payload")
    q, dq, theta = x[:n], x[n : 2 * n], x[2 * n : 3 * n]
    chain = sym.chain(q)[0]
    jacobians = [ca.jacobian(chain[:, point], q) for point in points]
    stacked = ca.vertcat(*jacobians)
    mobility = stacked @ ca.solve(sym.mass_matrix(q, payload), stacked.T)
    coupling = ca.DM(robot.coupling)
    delta = theta - q - coupling @ q
    holding = ca.solve(ca.DM.eye(n) + coupling.T, sym.gravity(q, payload))  # spring torques at rest
    delta_g = sym.spring_deflection(holding)
    gap = [
        s.energy(delta[i]) - s.energy(delta_g[i]) - holding[i] * (delta[i] - delta_g[i])
        for i, s in enumerate(robot.springs)
    ]
    return ca.Function(
        "contact_terms",
        [x, payload],
        [
            ca.densify(stacked @ dq),
            ca.densify(
                ca.vertcat(*(ca.vec(mobility[3 * i : 3 * i + 3, 3 * i : 3 * i + 3]) for i in range(len(points))))
            ),
            ca.densify(ca.vertcat(*(sum(gap[:point], ca.SX(0)) for point in points))),  # the joints that move it
        ],
        ["x", "payload"],
        ["v", "mobility", "spring_energy"],
    )


def energy_margin_rows(
    robot: RobotModel, point: int, region: BodyRegion, kind: ContactKind, x, payload, share: float = 1.0
):
    """The safe-contact rule as one smooth row (>= 0 when it holds), for the OCP: within ``share``
    of the limit, ``mu v^2 / 2 + E_s <= share F^2 / (2k)``, multiplied by ``2 |v|^2 / mu``
    [m^4/s^4]: ``(share F^2/k - 2 E_s)(|v|^2 / m_H + v^T J M^-1 J^T v) - |v|^4``."""
    v, mobility, spring = contact_terms(robot, (point,))(x, payload)
    speed2 = ca.sumsqr(v)
    budget = share * region.force_limit(kind) ** 2 / region.stiffness - 2.0 * spring
    return budget * (speed2 / region.mass + ca.bilin(ca.reshape(mobility, 3, 3), v, v)) - speed2**2


@dataclass(frozen=True)
class ContactAlong:
    """A point's contact figures over N states: speed [m/s], reflected mass [kg] along its motion
    (at rest: the heaviest direction's), and the springs' energy beyond holding gravity [J]."""

    speed: np.ndarray
    reflected_mass: np.ndarray
    spring_energy: np.ndarray

    def reduced_mass(self, region: BodyRegion) -> np.ndarray:
        return region.reduced_mass(self.reflected_mass)

    def speed_limit(self, region: BodyRegion, kind: ContactKind) -> np.ndarray:
        """``F_max / sqrt(mu k)`` [m/s] at each state."""
        return region.speed_limit(kind, self.reflected_mass)

    def energy(self, region: BodyRegion) -> np.ndarray:
        """What a contact with ``region`` could receive [J]: ``mu v^2 / 2`` plus the springs'."""
        return 0.5 * self.reduced_mass(region) * self.speed**2 + self.spring_energy


def contact_along(robot: RobotModel, points: tuple[int, ...], x: np.ndarray, payload: np.ndarray) -> list[ContactAlong]:
    """:class:`ContactAlong` of each chain point of ``points`` over the states ``x`` (N, 4n)
    carrying ``payload`` (N,) [kg]."""
    v, mobility, spring = over_rows(contact_terms(robot, tuple(points)), x, np.asarray(payload, float)[:, None])
    out = []
    for i in range(len(points)):
        velocity, matrix = v[:, 3 * i : 3 * i + 3], mobility[:, 9 * i : 9 * i + 9].reshape(-1, 3, 3)
        speed = np.linalg.norm(velocity, axis=1)
        moving = speed > 1e-9
        u = np.where(moving[:, None], velocity / np.where(moving, speed, 1.0)[:, None], 0.0)
        along = np.einsum("ni,nij,nj->n", u, matrix, u)
        resting = ~moving
        along[resting] = np.maximum(np.linalg.eigvalsh(matrix[resting])[:, 0], 0.0)  # the heaviest direction
        with np.errstate(divide="ignore"):
            out.append(ContactAlong(speed, 1.0 / along, spring[:, i]))
    return out
