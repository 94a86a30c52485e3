"""The derivative cache: a Function compiled once to C, loaded from disk after, the same values
either way, and the compile step named while it runs."""

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from biorob_ocp.common import compile as cache
from biorob_ocp.common.progress import announcing


def test_a_function_compiles_once_says_so_and_evaluates_as_casadi(tmp_path, monkeypatch):
    monkeypatch.setenv("BIOROB_OCP_CACHE", str(tmp_path))
    x = ca.SX.sym("x", 3)
    f = ca.Function("cache_probe", [x], [ca.sin(x) * ca.sumsqr(x)])
    heard = []
    with announcing(heard.append):
        first = cache.compiled(f)
        again = cache.compiled(f)
    if cache.compiler() is None:  # no C compiler: CasADi's virtual machine, nothing to announce
        assert heard == []
        return
    assert heard == ["compiling cache_probe (first run; cached after)"]  # once: the second is loaded
    assert len(list(tmp_path.glob("cache_probe_*.so"))) == 1
    point = np.array([0.3, -1.2, 2.0])
    for g in (first, again):
        np.testing.assert_allclose(np.array(g(point)).ravel(), np.array(f(point)).ravel(), rtol=1e-14)


QUICK_PROBE = """
import sys
sys.path.insert(0, sys.argv[1])
from biorob_ocp.common import compile as cache
from test_compile import _quick_probe
f = _quick_probe()
quick, = cache.compiled_together([f], ("-O1",), quick=("-O0",))
optimized = cache.Library((f,)).path(("-O1",))
print(cache.Library((f,)).path(("-O0",)).exists(), optimized.exists(), optimized.with_suffix(".c").exists(),
      any(optimized.parent.glob("*.building")))
"""


def _quick_probe() -> ca.Function:
    x = ca.SX.sym("x", 4)
    return ca.Function("quick_probe", [x], [ca.exp(-x) * ca.cos(3 * x) / (1 + ca.sumsqr(x)), ca.mtimes(x.T, x) ** 1.5])


def test_a_quick_first_build_leaves_the_optimized_one_to_the_background_at_exit(tmp_path, monkeypatch):
    """A process's first call builds at -O0 and returns it at once, and nothing else compiles
    while the process runs; when it exits, -O1 is built from the source the quick build left;
    the calls after load it; both give bit-identical results."""
    import subprocess
    import sys
    import time

    monkeypatch.setenv("BIOROB_OCP_CACHE", str(tmp_path))
    if cache.compiler() is None:
        pytest.skip("no C compiler: nothing is built")
    run = subprocess.run(
        [sys.executable, "-c", QUICK_PROBE, str(Path(__file__).parent)], capture_output=True, text=True, check=True
    )
    # while it ran: the quick library, its optimized one's source; no optimized one, no build under way
    assert run.stdout.split() == ["True", "False", "True", "False"]
    f = _quick_probe()
    optimized = cache.Library((f,)).path(("-O1",))
    deadline = time.time() + 120  # the build ends when its marker is gone (it goes just after the library lands)
    while (not optimized.exists() or list(tmp_path.glob("*.building"))) and time.time() < deadline:
        time.sleep(0.2)
    assert optimized.exists(), "the background build did not finish"
    assert not list(tmp_path.glob("*.building")) and not list(tmp_path.glob("*.c"))  # cleaned up after itself
    heard = []
    with announcing(heard.append):
        (loaded,) = cache.compiled_together([f], ("-O1",), quick=("-O0",))
        (quick,) = cache.compiled_together([f], ("-O0",))
    assert heard == []  # nothing compiled: both loaded
    assert loaded.class_name() == quick.class_name() == "External"
    rng = np.random.default_rng(0)
    for point in rng.normal(size=(20, 4)):
        for a, b in zip(quick.call([point]), loaded.call([point])):
            assert np.array_equal(np.array(a), np.array(b))  # bit for bit


def _quick_build_here() -> str:
    """A quick build of the probe where this runs (a Dask worker that will not exit, as on a
    cluster that outlives the client: no atexit hook): the -O1 library's path."""
    import atexit

    atexit.unregister(cache.build_pending)
    f = _quick_probe()
    cache.compiled_together([f], ("-O1",), quick=("-O0",))
    return str(cache.Library((f,)).path(("-O1",)))


def test_a_dask_workers_background_builds_start_when_the_client_closes(tmp_path, monkeypatch):
    """A quick build on a Dask worker leaves -O1 to the background, and the worker starts it when
    the client closes, even if the worker itself lives on (a real cluster's)."""
    import sys
    import time

    import cloudpickle

    from biorob_ocp.common.cluster import Cluster

    monkeypatch.setenv("BIOROB_OCP_CACHE", str(tmp_path))  # the workers inherit it
    if cache.compiler() is None:
        pytest.skip("no C compiler: nothing is built")
    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import this file
    try:
        with Cluster() as cluster:
            optimized = Path(cluster.client.submit(_quick_build_here, pure=False).result())
            assert not optimized.exists() and optimized.with_suffix(".c").exists()  # left for later
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    deadline = time.time() + 120
    while not optimized.exists() and time.time() < deadline:
        time.sleep(0.2)
    assert optimized.exists(), "the worker did not start its background build"


def test_an_interpreted_first_build_compiles_only_in_the_background(tmp_path, monkeypatch):
    """With ``interpreted_first`` a first build returns the Function itself (nothing compiled
    now, not even with quick flags; nothing announced); its -O1 library is built by
    ``build_pending`` (at exit), the next call loads it, and both give the same values to the bit."""
    import time

    monkeypatch.setenv("BIOROB_OCP_CACHE", str(tmp_path))
    monkeypatch.setattr(cache, "_PENDING", {})  # this test's builds only
    if cache.compiler() is None:
        pytest.skip("no C compiler: nothing is built")
    x = ca.SX.sym("x", 3)
    f = ca.Function("interpreted_probe", [x], [ca.sin(x) * ca.cos(x[::-1]) / (2 + x**2), ca.sumsqr(x) * x[0]])
    library = cache.Library((f,), interpreted_first=True)
    heard = []
    with announcing(heard.append):
        ((first,),) = cache.compiled_libraries([library], ("-O1",), quick=("-O0",))
    assert heard == [] and first.class_name() == "SXFunction"
    assert not cache.Library((f,)).path(("-O0",)).exists()
    assert not list(tmp_path.iterdir())  # nothing built or under way until
    cache.build_pending()  # the process exits, or this
    deadline = time.time() + 120
    while not library.path(("-O1",)).exists() and time.time() < deadline:
        time.sleep(0.2)
    loaded = cache.compiled_in_background(f)
    assert loaded.class_name() == "External"
    for point in np.random.default_rng(4).normal(size=(20, 3)):
        for a, b in zip(first.call([point]), loaded.call([point])):
            assert np.array_equal(np.array(a), np.array(b))


def test_an_external_with_derivatives_gives_casadis_first_and_second_derivatives(tmp_path, monkeypatch):
    """AD through the compiled external (an MX expression calling it, as FATROP's problem does)
    agrees with CasADi's own SX derivatives to rounding: the compiled Jacobian and the reverse's
    Jacobian are found (without them in the library CasADi cannot differentiate the external and
    raises)."""
    monkeypatch.setenv("BIOROB_OCP_CACHE", str(tmp_path))
    if cache.compiler() is None:
        pytest.skip("no C compiler: nothing is built")
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p")
    f = ca.Function("derivative_probe", [x, p], [ca.vertcat(ca.sin(x[0] * x[1]) * p, ca.exp(x[2]) * x[0] ** 3)])
    (external,) = cache.compiled_together([f], ("-O0",), derivatives=cache.Derivatives.SECOND_ORDER)
    assert isinstance(external, ca.Function) and external.class_name() == "External"
    lam = np.array([0.7, -1.3])
    derivatives = {}
    for name, g, sym in (("sx", f, ca.SX), ("external", external, ca.MX)):
        xs, ps = sym.sym("x", 3), sym.sym("p")
        out = g(xs, ps)
        hessian = ca.hessian(ca.dot(ca.DM(lam), out), xs)[0]
        derivatives[name] = ca.Function(name, [xs, ps], [ca.jacobian(out, xs), hessian])
    rng = np.random.default_rng(1)
    for point in rng.normal(size=(10, 4)):
        for a, b in zip(derivatives["sx"](point[:3], point[3]), derivatives["external"](point[:3], point[3])):
            np.testing.assert_allclose(np.array(b), np.array(a), rtol=1e-12, atol=1e-12)


def test_one_library_holds_several_functions_and_a_reverse_sweep_through_each(tmp_path, monkeypatch):
    """Two Functions in one library (one file, one compiler process), each with its reverse
    sweep: the gradient of an MX expression calling them agrees with CasADi's SX gradient, and a
    second derivative, which the library does not hold, is refused rather than guessed."""
    monkeypatch.setenv("BIOROB_OCP_CACHE", str(tmp_path))
    if cache.compiler() is None:
        pytest.skip("no C compiler: nothing is built")
    x = ca.SX.sym("x", 3)
    f = ca.Function("reverse_probe_f", [x], [ca.vertcat(ca.sin(x[0]) * x[1], x[2] ** 3)])
    h = ca.Function("reverse_probe_h", [x], [ca.exp(x[0] - x[2]) * x[1]])
    built_f, built_h = cache.compiled_libraries([cache.Library((f, h), cache.Derivatives.REVERSE)], ("-O0",))[0]
    assert len(list(tmp_path.glob("*.so"))) == 1
    gradients = {}
    for name, (a, b), sym in (("sx", (f, h), ca.SX), ("external", (built_f, built_h), ca.MX)):
        xs = sym.sym("x", 3)
        total = ca.dot(ca.DM([0.4, -2.0]), a(xs)) + 3 * b(xs)
        gradients[name] = ca.Function(name, [xs], [ca.gradient(total, xs)])
    for point in np.random.default_rng(2).normal(size=(10, 3)):
        np.testing.assert_allclose(
            np.array(gradients["external"](point)), np.array(gradients["sx"](point)), rtol=1e-12, atol=1e-12
        )
    xs = ca.MX.sym("x", 3)
    with pytest.raises(RuntimeError, match="cannot be calculated|has_derivative|jacobian"):
        ca.Function("second", [xs], [ca.hessian(ca.sum1(built_f(xs)), xs)[0]])
