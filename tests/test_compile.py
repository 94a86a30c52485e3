"""The derivative cache: a Function compiled once to C, loaded from disk after, the same values
either way, and the compile step named while it runs."""

import casadi as ca
import numpy as np

from biorob_ocp import compile as cache


def test_a_function_compiles_once_says_so_and_evaluates_as_casadi(tmp_path, monkeypatch):
    monkeypatch.setenv("BIOROB_OCP_CACHE", str(tmp_path))
    x = ca.SX.sym("x", 3)
    f = ca.Function("cache_probe", [x], [ca.sin(x) * ca.sumsqr(x)])
    heard = []
    with cache.announcing(heard.append):
        first = cache.compiled(f)
        again = cache.compiled(f)
    if cache.compiler() is None:    # no C compiler: CasADi's virtual machine, nothing to announce
        assert heard == []
        return
    assert heard == ["compiling cache_probe (first run; cached after)"]    # once: the second is loaded
    assert len(list(tmp_path.glob("cache_probe_*.so"))) == 1
    point = np.array([0.3, -1.2, 2.0])
    for g in (first, again):
        np.testing.assert_allclose(np.array(g(point)).ravel(), np.array(f(point)).ravel(), rtol=1e-14)
