"""Large models: memory exhaustion at each stage of the path from a problem to its steps is a
ModelTooLargeError naming the stage and what to try (never casadi's raw std::bad_alloc or a bare
MemoryError), and an ordinary error at the same place passes through as it was; the
matrix-free Newton of large kernels takes the expanded Newton's steps.

The exhaustion is simulated (a casadi call made to raise what casadi raises when it runs out),
so that no test eats memory; bench/trees.py runs real chains into the limit. The matrix-free
path is forced on a small chain (EXPAND_LIMIT = 0)."""

import warnings

import numpy as np
import pytest

import geomech as gm
from geomech import compiled, control, integrators
from geomech.compiled import source as source_module
from geomech.integrators import base
from geomech.shooting import BoundaryValueProblem, shoot

from conftest import PAPER_Z0, random_chain_model

BAD_ALLOC = "Error in Function::Function for 'jac_r' [SXFunction] at .../casadi/core/function.cpp:241: std::bad_alloc"


def raising(error):
    def raise_it(*args, **kwargs):
        raise error

    return raise_it


def sleigh_problem():
    """A fresh problem (nothing cached on it) on the sleigh, its (3 velocities), and a state."""
    return gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=2.0)), PAPER_Z0


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path / "geomech-cache"))
    monkeypatch.setattr(compiled, "_LOADED", {})


@pytest.mark.parametrize("error", [RuntimeError(BAD_ALLOC), MemoryError()], ids=["bad_alloc", "MemoryError"])
def test_building_the_problem(monkeypatch, error):
    system = gm.models.chaplygin_sleigh(m=2.0)
    monkeypatch.setattr(control.OptimalControlProblem, "_check_regular", raising(error))
    with pytest.raises(
        gm.ModelTooLargeError,
        match=r"out of memory while building the optimal control problem "
        r".*\(3 velocities\).*lock=\{joint: value\}.*free memory",
    ):
        gm.OptimalControlProblem(system)
    monkeypatch.setattr(control.OptimalControlProblem, "_check_regular", raising(RuntimeError("other")))
    with pytest.raises(RuntimeError, match="^other$"):
        gm.OptimalControlProblem(system)


@pytest.mark.parametrize("error", [RuntimeError(BAD_ALLOC), MemoryError()], ids=["bad_alloc", "MemoryError"])
def test_building_the_kernels(monkeypatch, error):
    method = integrators.get("midpoint")
    monkeypatch.setattr(type(method), "_kernels", raising(error))
    ocp, z0 = sleigh_problem()
    with pytest.raises(gm.ModelTooLargeError, match=r"while building the kernels of midpoint \(3 velocities\)"):
        gm.integrate(ocp, z0, 0.02, 0.01, "midpoint", backend="python")
    monkeypatch.setattr(type(method), "_kernels", raising(RuntimeError("other")))
    with pytest.raises(RuntimeError, match="^other$"):
        gm.integrate(ocp, z0, 0.02, 0.01, "midpoint", backend="python")


@pytest.mark.parametrize("error", [RuntimeError(BAD_ALLOC), MemoryError()], ids=["bad_alloc", "MemoryError"])
def test_building_newtons_derivatives_and_the_step_jacobians(monkeypatch, error):
    """The Python loop's Newton (its Jacobian built at the first step) and shooting's step
    Jacobians; shooting does not take the error for a rejected trial point."""
    ocp, z0 = sleigh_problem()
    monkeypatch.setattr(base.Kernel, "newton", property(raising(error)))
    with pytest.raises(gm.ModelTooLargeError, match=r"while building Newton's derivatives of midpoint's kernels"):
        gm.integrate(ocp, z0, 0.02, 0.01, "midpoint", backend="python")
    with pytest.raises(gm.ModelTooLargeError, match=r"while building the derivatives of midpoint's kernels"):
        integrators.step_jacobian(integrators.get("midpoint"), ocp, z0, 0.01)
    bvp = BoundaryValueProblem(ocp, [0.1, -0.2, 0.3, 0.2, -0.1], [0.3, 0.1, 0.4, 0.0, 0.0], 0.2)
    with pytest.raises(gm.ModelTooLargeError, match=r"\(3 velocities\)"):
        shoot(bvp, h=0.1, backend="python")
    monkeypatch.setattr(base.Kernel, "newton", property(raising(RuntimeError("other"))))
    with pytest.raises(RuntimeError, match="^other$"):
        gm.integrate(ocp, z0, 0.02, 0.01, "midpoint", backend="python")


def test_forced_kernels(monkeypatch):
    import geomech.forced as forced

    system = gm.models.chaplygin_sleigh(m=2.0)
    monkeypatch.setattr(forced, "_kernels_of", raising(RuntimeError(BAD_ALLOC)))
    with pytest.raises(gm.ModelTooLargeError, match=r"while building the forced kernels of midpoint \(3 velocities\)"):
        forced.forced_kernels(system, "midpoint")
    monkeypatch.setattr(forced, "_kernels_of", raising(RuntimeError("other")))
    with pytest.raises(RuntimeError, match="^other$"):
        forced.forced_kernels(system, "midpoint")


@pytest.mark.parametrize(
    "stage, target", [("building the casadi functions", "kernel_functions"), ("generating the C", "casadi_code")]
)
def test_building_the_compiled_library(monkeypatch, stage, target):
    """The library's casadi functions and its C: backend='compiled' names the stage and says
    backend='python' (in integrate and in shooting's flow); 'auto' warns with that message and
    runs the Python loop."""
    ocp, z0 = sleigh_problem()
    monkeypatch.setattr(source_module, target, raising(RuntimeError(BAD_ALLOC)))
    with pytest.raises(
        gm.ModelTooLargeError,
        match=rf"while {stage} of the compiled library of midpoint for "
        r"chaplygin_sleigh \(3 velocities\).*backend='python'",
    ):
        gm.integrate(ocp, z0, 0.02, 0.01, "midpoint", backend="compiled")
    bvp = BoundaryValueProblem(ocp, [0.1, -0.2, 0.3, 0.2, -0.1], [0.3, 0.1, 0.4, 0.0, 0.0], 0.2)
    with pytest.raises(gm.ModelTooLargeError, match=rf"while {stage} of the compiled library"):
        shoot(bvp, h=0.1, backend="compiled")  # not taken for a rejected trial point
    monkeypatch.setattr(compiled, "COMPILE_SECONDS", {level: (1e-9, 0.0) for level in compiled.COMPILE_SECONDS})
    ocp, z0 = sleigh_problem()
    with pytest.warns(gm.GeomechWarning, match=rf"compiling midpoint .* failed \(out of memory while {stage}"):
        run = gm.integrate(ocp, z0, 0.5, 0.01, "midpoint", backend="auto")
    expected = gm.integrate(ocp, z0, 0.5, 0.01, "midpoint", backend="python")
    np.testing.assert_array_equal(run.z, expected.z)
    monkeypatch.setattr(source_module, target, raising(RuntimeError("other")))
    with pytest.raises(RuntimeError, match="^other$"):
        gm.integrate(sleigh_problem()[0], z0, 0.02, 0.01, "midpoint", backend="compiled")


def test_building_the_kernels_in_mx_falls_back_to_sx_but_not_when_out_of_memory(monkeypatch):
    """A kernel that cannot be written in MX is expanded in SX (an ordinary RuntimeError);
    memory exhaustion there is not taken for that."""
    method = integrators.get("midpoint")
    original = type(method)._kernels

    def mx_fails(error):
        def kernels(self, problem):
            if getattr(problem, "symbol", None) is not None and problem.symbol.__name__ == "MX":
                raise error
            return original(self, problem)

        return kernels

    view = compiled.kernel_view(sleigh_problem()[0])
    assert view.symbol.__name__ == "MX"  # the case this test is about
    monkeypatch.setattr(type(method), "_kernels", mx_fails(RuntimeError("no MX here")))
    ocp, z0 = sleigh_problem()
    run = gm.integrate(ocp, z0, 0.02, 0.01, "midpoint", backend="compiled")
    assert np.abs(run.z - gm.integrate(ocp, z0, 0.02, 0.01, "midpoint", backend="python").z).max() < 1e-12
    monkeypatch.setattr(type(method), "_kernels", mx_fails(RuntimeError(BAD_ALLOC)))
    other = gm.OptimalControlProblem(gm.models.chaplygin_sleigh(m=2.3))  # a library not loaded yet
    with pytest.raises(gm.ModelTooLargeError, match=r"out of memory while building the kernels of midpoint"):
        gm.integrate(other, z0, 0.02, 0.01, "midpoint", backend="compiled")


@pytest.mark.parametrize(
    "said",
    [
        "cc1: out of memory allocating 1048576 bytes after a total of 7868342272 bytes",
        "gcc: fatal error: Killed signal terminated program cc1",
        "virtual memory exhausted: Cannot allocate memory",
        "LLVM ERROR: out of memory",
    ],
)
def test_the_compiler_running_out_of_memory(monkeypatch, said):
    """The compiler's own out-of-memory messages (gcc under a memory limit or stopped by the OOM
    killer, clang) are a ModelTooLargeError quoting the compiler; another compiler failure stays
    CompilerUnavailable."""
    ocp, z0 = sleigh_problem()
    monkeypatch.setattr(compiled.build, "start_compile", lambda *args, **kwargs: (None, None))  # no compiler runs
    failure = f"the C compiler failed (cc -O1 -shared gm.c -o gm.so -lm):\ngm.c: In function 'f':\n{said}\n"
    monkeypatch.setattr(compiled.build, "_compile", raising(compiled.CompilerUnavailable(failure)))
    with pytest.raises(gm.ModelTooLargeError) as raised:
        gm.integrate(ocp, z0, 0.02, 0.01, "midpoint", backend="compiled")
    message = str(raised.value)
    assert "out of memory while compiling the C of the compiled library of midpoint" in message
    assert f"(the compiler: {said})" in message and "backend='python'" in message
    other = "the C compiler failed (cc -O1 -shared gm.c -o gm.so -lm):\ngm.c:1:1: error: expected ';'"
    monkeypatch.setattr(compiled.build, "_compile", raising(compiled.CompilerUnavailable(other)))
    with pytest.raises(compiled.CompilerUnavailable, match="expected ';'") as raised:
        gm.integrate(sleigh_problem()[0], z0, 0.02, 0.01, "midpoint", backend="compiled")
    assert not isinstance(raised.value, gm.ModelTooLargeError)


def test_an_ordinary_runtime_error_mentioning_memory_is_not_exhaustion():
    """Only MemoryError and casadi's std::bad_alloc count, not any message about memory."""
    from geomech.errors import out_of_memory, symbolic_memory

    assert out_of_memory(MemoryError()) and out_of_memory(RuntimeError(BAD_ALLOC))
    assert not out_of_memory(RuntimeError("the memory of the solver was released"))
    assert not out_of_memory(ValueError("bad_alloc"))  # a ValueError is bad input, never exhaustion
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(RuntimeError, match="memory of the solver"):
            with symbolic_memory("testing", 3):
                raise RuntimeError("the memory of the solver was released")


# the matrix-free Newton of large kernels (integrators/matrix_free.py), forced on a small chain


@pytest.fixture(scope="module")
def chain():
    """The 8-joint random chain (revolute and prismatic joints, random placements and
    inertias), unconstrained, and a state with non-zero costates."""
    system = gm.NonholonomicSystem(gm.RobotModel(random_chain_model()), [])
    rng = np.random.default_rng(5)
    ocp = gm.OptimalControlProblem(system)
    z0 = np.concatenate(
        [
            0.3 * rng.standard_normal(ocp.nq),
            0.3 * rng.standard_normal(system.k),
            0.2 * rng.standard_normal(ocp.nz - ocp.nq - system.k),
        ]
    )
    return system, z0


def chain_steps(system, z0, method, h, expand_limit, monkeypatch, jacobian=True):
    """``(z1, iterations, dz1/dz0 or None, kernels)`` of one step on a fresh problem with
    EXPAND_LIMIT set."""
    monkeypatch.setattr(base, "EXPAND_LIMIT", expand_limit)
    ocp = gm.OptimalControlProblem(system)
    integrator = integrators.get(method)
    z1, its, _ = base.step_with_contraction(integrator, ocp, z0, h)
    kernels = [kernel for kernel, _ in integrator.kernels(ocp)]
    if not jacobian:
        return z1, its, None, kernels
    return z1, its, integrators.step_jacobian(integrator, ocp, z0, h)[1], kernels


@pytest.mark.parametrize("method", ["midpoint", "stormer-verlet", "gauss2"])
def test_matrix_free_newton_takes_the_expanded_newtons_steps(chain, monkeypatch, method):
    """Forced matrix-free (EXPAND_LIMIT = 0), Newton on GMRES products takes the expanded
    Jacobian's steps: the same iterations and the same step to 1e-12, and the step Jacobian
    (shooting's, by directional derivatives) the same to 1e-10."""
    system, z0 = chain
    expanded = chain_steps(system, z0, method, 0.05, 10**15, monkeypatch)
    free = chain_steps(system, z0, method, 0.05, 0, monkeypatch)
    assert not any(k.matrix_free for k in expanded[3]) and all(k.matrix_free for k in free[3] if k.nw)
    assert all(k._free.products > 0 for k in free[3] if k.nw)  # it ran on products, not on dr/dw
    assert all(k._newton is None for k in free[3])  # and never built the expanded Jacobian
    assert free[1] == expanded[1] > 0
    assert np.abs(free[0] - expanded[0]).max() <= 1e-12 * max(1.0, np.abs(expanded[0]).max())
    assert np.abs(free[2] - expanded[2]).max() <= 1e-10 * max(1.0, np.abs(expanded[2]).max())


def test_matrix_free_newton_stops_by_the_convergence_rule(chain, monkeypatch):
    """integrators.base.converged decides when the matrix-free Newton stops: each iterate is
    put to it, the iteration stops at the first it accepts, and a looser rule stops sooner."""
    system, z0 = chain
    calls = []
    rule = base.converged

    def recorded(residual, previous, **options):
        calls.append(rule(residual, previous, **options))
        return calls[-1]

    monkeypatch.setattr(base, "converged", recorded)
    _, its, _, kernels = chain_steps(system, z0, "midpoint", 0.05, 0, monkeypatch, jacobian=False)
    assert kernels[0].matrix_free and calls == [False] * its + [True] and its >= 3
    calls.clear()
    monkeypatch.setattr(base, "converged", lambda residual, previous, **options: residual <= 1e-6)
    _, loose, _, _ = chain_steps(system, z0, "midpoint", 0.05, 0, monkeypatch, jacobian=False)
    assert loose < its


def test_a_kernel_that_cannot_be_written_in_mx_is_expanded(chain, monkeypatch):
    """Where the matrix-free products cannot be built (a kernel written for SX only), Newton
    goes on with the expanded Jacobian; exhaustion there stays a ModelTooLargeError."""
    system, z0 = chain
    expanded = chain_steps(system, z0, "midpoint", 0.05, 10**15, monkeypatch)
    monkeypatch.setattr(base, "MatrixFreeNewton", raising(NotImplementedError("SX only")))
    z1, its, _, kernels = chain_steps(system, z0, "midpoint", 0.05, 0, monkeypatch)
    assert kernels[0]._free is False and not kernels[0].matrix_free and kernels[0]._newton is not None
    assert its == expanded[1] and np.abs(z1 - expanded[0]).max() <= 1e-14
    monkeypatch.setattr(base, "MatrixFreeNewton", raising(RuntimeError(BAD_ALLOC)))
    with pytest.raises(gm.ModelTooLargeError, match="Newton's derivatives of midpoint"):
        chain_steps(system, z0, "midpoint", 0.05, 0, monkeypatch)


def test_ordinary_models_keep_the_expanded_newton():
    """The models of the examples are far below EXPAND_LIMIT: their Python steps are unchanged."""
    for system in (gm.models.chaplygin_sleigh(), gm.models.rolling_disk()):
        ocp = gm.OptimalControlProblem(system)
        for method in ("midpoint", "gauss2", "stormer-verlet"):
            assert not any(k.matrix_free for k, _ in integrators.get(method).kernels(ocp))


def test_gmres_solves_to_its_tolerance_and_preconditioning_shortens_it():
    from geomech.integrators.matrix_free import gmres

    rng = np.random.default_rng(2)
    A = np.eye(40) + 0.3 * rng.standard_normal((40, 40)) / np.sqrt(40)
    P = A + 0.01 * rng.standard_normal((40, 40))  # a preconditioner near A
    b = rng.standard_normal(40)
    x, its = gmres(lambda v: A @ v, b, lambda v: np.linalg.solve(P, v))
    assert np.linalg.norm(A @ x - b) <= 1e-12 * np.linalg.norm(b) and its < 15
    x, plain = gmres(lambda v: A @ v, b, lambda v: v)
    assert np.linalg.norm(A @ x - b) <= 1e-12 * np.linalg.norm(b) and plain > its
    assert gmres(lambda v: A @ v, np.zeros(40), lambda v: v)[0].tolist() == [0.0] * 40
