"""The argument rules shared by the time loops and shooting (geomech.arguments): the backend
vocabulary, its old names, and the time loops' dispatch by it."""

import warnings

import numpy as np
import pytest

import geomech as gm
from geomech import arguments, compiled

from conftest import PAPER_Z0


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path_factory.getbasetemp() / "geomech-cache"))


def test_backend_names():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in arguments.BACKENDS:
            assert arguments.backend(name, "f") == name
    for old, new in arguments.DEPRECATED.items():
        with pytest.warns(DeprecationWarning, match=rf"f\(backend='{old}'\) is deprecated.*backend='{new}'"):
            assert arguments.backend(old, "f") == new
    for bad in ("C", "fast", None, 1, ["auto"]):
        with pytest.raises(gm.GeomechInputError, match=r"backend must be one of \('auto', 'compiled', 'python'\)"):
            arguments.backend(bad, "f")


def test_old_names_still_run_with_a_deprecation_warning(paper_ocp):
    expected = gm.integrate(paper_ocp, PAPER_Z0, 0.2, 0.05, backend="compiled")
    with pytest.warns(DeprecationWarning, match=r"integrate\(backend='c'\)"):
        old = gm.integrate(paper_ocp, PAPER_Z0, 0.2, 0.05, backend="c")
    np.testing.assert_array_equal(old.z, expected.z)
    with pytest.warns(DeprecationWarning, match="virtual-machine runner is removed"):
        python = gm.integrate(paper_ocp, PAPER_Z0, 0.2, 0.05, backend="casadi")
    np.testing.assert_array_equal(python.z, gm.integrate(paper_ocp, PAPER_Z0, 0.2, 0.05, backend="python").z)
    with pytest.warns(DeprecationWarning, match=r"integrate_compiled\(backend='adaptive'\)"):
        compiled.integrate_compiled(paper_ocp, PAPER_Z0, 0.2, 0.05, backend="adaptive")


def test_the_compiled_runner_refuses_the_python_backend(paper_ocp):
    with pytest.raises(gm.GeomechInputError, match="backend='python'"):
        compiled.integrate_compiled(paper_ocp, PAPER_Z0, 0.2, 0.05, backend="python")


@pytest.mark.parametrize("backend", ["compiled", "python"])  # "auto": below, on a cold cache
def test_batch_backends_equal_separate_runs(paper_ocp, backend):
    Z0 = PAPER_Z0 + 0.05 * np.random.default_rng(3).standard_normal((3, PAPER_Z0.size))
    runs = gm.integrate_batch(paper_ocp, Z0, 0.3, 0.05, "midpoint", backend=backend)
    for b, run in enumerate(runs):
        alone = gm.integrate(paper_ocp, Z0[b], 0.3, 0.05, "midpoint", backend=backend)
        np.testing.assert_array_equal(run.z, alone.z)


def test_batch_auto_on_a_cold_cache_is_the_python_loop(tmp_path, monkeypatch):
    """A short batch on a cold cache compiles nothing: every trajectory is the reference's, bit
    for bit (backend="auto" never waits for a compiler)."""
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path))
    monkeypatch.setattr(compiled, "_LOADED", {})
    ocp = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=1.3))
    Z0 = PAPER_Z0 + 0.05 * np.random.default_rng(4).standard_normal((2, PAPER_Z0.size))
    runs = gm.integrate_batch(ocp, Z0, 0.1, 0.02, "midpoint")
    for b, run in enumerate(runs):
        np.testing.assert_array_equal(run.z, gm.integrate(ocp, Z0[b], 0.1, 0.02, "midpoint", backend="python").z)
    assert not compiled._BUILDS and not list(tmp_path.glob("*.so"))
