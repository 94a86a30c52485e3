"""SQP with OSQP (``biorob_ocp.sqp``): against IPOPT on a classic NLP and on the OCP, and its
config restriction."""

import casadi as ca
import numpy as np
import pytest
import yaml
from conftest import TASK, plan_optimal_variant

from biorob_ocp import Method, plan
from biorob_ocp.ocp.solvers import sqp_algorithm as sqp
from biorob_ocp.ocp.solvers.sqp import scipy_csc


def test_sqp_matches_ipopt_on_hs071():
    """Hock-Schittkowski 71: an indefinite Lagrangian, one active inequality, one equality and an
    active bound; the SQP reaches IPOPT's point and multipliers (CasADi's sign convention)."""
    x = ca.SX.sym("x", 4)
    f = x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2]
    g = ca.vertcat(x[0] * x[1] * x[2] * x[3], ca.sumsqr(x))
    lam = ca.SX.sym("lam", 2)
    first = ca.Function("first", [x], [f, ca.gradient(f, x), g, ca.jacobian(g, x)])
    hessian = ca.Function("hessian", [x, lam], [ca.hessian(f + ca.dot(lam, g), x)[0]])
    bounds = dict(lbx=np.ones(4), ubx=np.full(4, 5.0), lbg=np.array([25.0, 40.0]), ubg=np.array([np.inf, 40.0]))

    def evaluate(v):
        f_v, grad, g_v, J = first(v)
        return float(f_v), np.array(grad).ravel(), np.array(g_v).ravel(), scipy_csc(J)

    nlp = sqp.NLP(
        evaluate,
        lambda v: evaluate(v)[::2],
        lambda v, l: scipy_csc(hessian(v, l)),
        **bounds,
        free=np.ones(4, bool),
        scaled=np.zeros(4, bool),
    )
    x0 = np.array([1.0, 5.0, 5.0, 1.0])
    result = sqp.solve(nlp, x0)
    reference = ca.nlpsol(
        "hs071", "ipopt", {"x": x, "f": f, "g": g}, {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-10}
    )(x0=x0, **bounds)
    assert result.status == "solved"
    np.testing.assert_allclose(result.x, np.array(reference["x"]).ravel(), atol=1e-5)
    assert result.f == pytest.approx(float(reference["f"]), rel=1e-8)
    np.testing.assert_allclose(result.lam_g, np.array(reference["lam_g"]).ravel(), atol=1e-4)
    assert nlp.violation(result.g).max() <= 1e-6


def test_sqp_and_ipopt_find_the_same_minimum_effort(task):
    """Oracle: the min-effort pick and place (fixed durations) through SQP-OSQP and IPOPT."""
    found = {}
    for solver in ("ipopt", "sqp"):
        small = task.variant(optimal={"intervals_per_phase": 20, "solver": solver, "objective": "min-effort"})
        result = plan(small, Method.OPTIMAL)
        assert result.status.value == "optimal"
        found[solver] = result
    ipopt, osqp_sqp = found["ipopt"].solution, found["sqp"].solution
    assert osqp_sqp.objective == pytest.approx(ipopt.objective, rel=1e-5)
    for a, b in zip(ipopt.solutions, osqp_sqp.solutions):
        np.testing.assert_allclose(b.T, a.T)  # the durations are fixed
        assert b.worst_violation <= 1e-6
        np.testing.assert_allclose(b.U, a.U, atol=5e-3)  # torque [Nm]: the same optimum


def test_sqp_with_min_time_is_a_one_line_config_error(tmp_path):
    raw = yaml.safe_load(TASK.read_text())
    raw.setdefault("optimal", {})["solver"] = "sqp"  # with the default objective, min-time
    result = plan_optimal_variant(yaml.safe_dump(raw), tmp_path / "out")
    assert result.returncode == 2
    line = result.stderr.strip()
    assert "\n" not in line and "optimal.solver" in line and "min-effort" in line and "ipopt" in line
    assert not (tmp_path / "out").exists()
