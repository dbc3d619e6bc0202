"""The compiled forced integrator (geomech.compiled.forced) against the Python reference loop of
gm.simulate: every method on a Lie group, several systems (R^n, SE(2) with wheel torques,
SE(2) x R, a configuration manifold N), controllers, the backend vocabulary, first use, steps
the C gives up on, errors and the compiler's absence."""

import logging
import warnings

import numpy as np
import pytest
from test_actuators import car as make_car
from test_actuators import cart as make_cart

import geomech as gm
from geomech import compiled, integrators
from geomech.forced import ForcedMethod, forced_problem

from conftest import assert_compiles_without_warnings

INPUT = np.array([200.0, 5.0])  # the car's propulsion (N) and steering torque (N m)
WHEELS = ("rear_left_wheel", "rear_right_wheel", "front_left_wheel", "front_right_wheel")


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path_factory.getbasetemp() / "geomech-cache"))


def rc_car():
    """models/rc_car.urdf: four rolling wheels, Ackermann-coupled steering hinges (h = 1), torques
    on the rear wheels."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the dropped dependent rolling rows, the projection onto N
        rc = gm.NonholonomicSystem.from_urdf(
            gm.models.model_path("rc_car.urdf"),
            [gm.RollingWheel(w) for w in WHEELS] + [gm.AckermannSteering("steer_left", "steer_right")],
            root_joint="planar",
            actuators=[gm.JointTorque("rear_left"), gm.JointTorque("rear_right")],
        )
        coordinates = np.zeros(rc.nv)
        coordinates[5] = 0.3  # the left steering hinge; the right one follows on N
        q0 = rc.project_configuration(rc.configuration(coordinates), tol=1.0)
    return rc, q0


@pytest.fixture(scope="module")
def systems():
    """name -> (system, q0, v0, T, h, u): R^3 with the paper's B = I, the two-wheel cart on SE(2)
    with wheel torques in its automatic basis, the car on SE(2) x R, the RC car on N."""
    sleigh = gm.models.chaplygin_sleigh(m=2.0, J=0.5, a=0.3)
    cart = make_cart("automatic")
    car = make_car()
    rc, rc_q0 = rc_car()
    return {
        "sleigh": (sleigh, sleigh.neutral(), sleigh.basis(sleigh.neutral()) @ [1.0, 0.4], 1.0, 0.02, [0.3, -0.2]),
        "cart": (cart, cart.neutral(), cart.basis(cart.neutral()) @ [1.0, 0.5], 1.0, 0.02, [0.4, -0.1]),
        "car": (car, car.configuration([0.0, 0.0, 0.3, 0.2]), None, 1.0, 0.02, INPUT),
        "rc_car": (rc, rc_q0, None, 0.5, 0.025, [0.02, 0.01]),
    }


def relative_difference(a, b):
    return np.abs(a - b).max() / max(1.0, np.abs(b).max())


def run(systems, name, method="midpoint", backend="compiled", **options):
    system, q0, v0, T, h, u = systems[name]
    options = {"u": u, **options}
    return gm.simulate(system, q0, v0, T, h, method, backend=backend, **options)


@pytest.mark.parametrize("method", integrators.available())
def test_every_method_compiled_equals_python_on_a_lie_group(systems, method):
    expected = run(systems, "car", method, backend="python")
    compiled_run = run(systems, "car", method)
    np.testing.assert_array_equal(compiled_run.t, expected.t)
    assert compiled_run.method == expected.method and compiled_run.z.shape == expected.z.shape
    assert relative_difference(compiled_run.z, expected.z) < 1e-12
    assert np.array_equal(compiled_run.u, expected.u)
    # the C iterates where the reference does (not the forced symplectic-euler-0: its predictor solves the step)
    assert np.array_equal(compiled_run.newton_iterations > 0, expected.newton_iterations > 0)


@pytest.mark.parametrize("name", ["sleigh", "cart", "rc_car"])
@pytest.mark.parametrize("method", ["midpoint", "projected-midpoint", "stormer-verlet", "rk4", "gauss2"])
def test_compiled_equals_python(systems, name, method):
    """R^3 (B = I), the cart's wheel torques in a basis that is not the closed form, and the RC car
    on its configuration manifold, where the compiled step keeps g(q_k) and phi_d at round-off."""
    expected = run(systems, name, method, backend="python")
    compiled_run = run(systems, name, method)
    assert relative_difference(compiled_run.z, expected.z) < 1e-12
    if name == "rc_car":
        assert np.abs(compiled_run.holonomic_residual()).max() < 1e-14
        if method in ("midpoint", "projected-midpoint", "stormer-verlet"):  # the maps; RK's phi_d is O(h^(p+1))
            assert np.abs(compiled_run.phi_d()).max() < 1e-14


def test_an_input_array_over_the_steps(systems):
    """A different input at each step (the inputs ride in the kernels' argument, not baked into
    the library): the compiled run equals the reference and differs from a constant input's."""
    system, q0, _, T, h, _ = systems["car"]
    steps = round(T / h)
    U = np.column_stack([250.0 * np.cos(0.7 * np.arange(steps) * h), 3.0 * np.sin(np.arange(steps) * h)])
    expected = gm.simulate(system, q0, None, T, h, u=U, backend="python")
    compiled_run = gm.simulate(system, q0, None, T, h, u=U, backend="compiled")
    assert relative_difference(compiled_run.z, expected.z) < 1e-12
    constant = gm.simulate(system, q0, None, T, h, u=U[0], backend="compiled")
    assert relative_difference(constant.z, compiled_run.z) > 1e-3


def test_a_controller_runs_one_compiled_step_at_a_time(systems):
    """u(t, q, v), sampled and held: called once per step with the state the compiled steps
    reached; the run equals the Python loop's, inputs and all."""
    system, q0, v0, T, h, _ = systems["cart"]
    calls = {"python": [], "compiled": []}

    def brake(backend):
        def u(t, q, v):
            calls[backend].append((t, q.copy()))
            return -0.05 * v[3:] + [0.1 * np.sin(t), 0.0]  # against the wheel speeds (N m per rad/s)

        return u

    expected = gm.simulate(system, q0, v0, T, h, u=brake("python"), backend="python")
    compiled_run = gm.simulate(system, q0, v0, T, h, u=brake("compiled"), backend="compiled")
    assert len(calls["compiled"]) == compiled_run.steps == len(calls["python"])
    assert [t for t, _ in calls["compiled"]] == [t for t, _ in calls["python"]]
    np.testing.assert_array_equal(calls["compiled"][7][1], compiled_run.q[7])
    assert relative_difference(compiled_run.z, expected.z) < 1e-12
    assert relative_difference(compiled_run.u, expected.u) < 1e-12
    assert np.abs(compiled_run.u).max() > 0.01  # the controller acted


def test_progress_and_an_uneven_last_step(systems):
    system, q0, v0, _, _, u = systems["sleigh"]
    calls = []
    compiled_run = gm.simulate(
        system, q0, v0, 0.25, 0.1, "gauss2", u=u, backend="compiled", progress=lambda i, n: calls.append((i, n))
    )
    np.testing.assert_allclose(compiled_run.t, [0, 0.1, 0.2, 0.25])
    assert calls[-1] == (3, 3)
    expected = gm.simulate(system, q0, v0, 0.25, 0.1, "gauss2", u=u, backend="python")
    assert relative_difference(compiled_run.z, expected.z) < 1e-12


def test_steps_the_chord_gives_up_on_are_redone_by_the_reference(systems):
    """max_iter = 3 is enough for Newton (2 iterations a step on the car) but not for the C's
    chord iteration (4 and a polish): every step falls back, and the run is the reference's."""
    expected = run(systems, "car", backend="python", max_iter=3)
    assert expected.newton_iterations.max() <= 3
    assert run(systems, "car").newton_iterations.min() > 3  # the chord needs more
    compiled_run = run(systems, "car", max_iter=3)
    np.testing.assert_array_equal(compiled_run.z, expected.z)
    np.testing.assert_array_equal(compiled_run.newton_iterations, expected.newton_iterations)


def test_newton_failure_is_reported_like_the_reference(systems):
    system, q0, _, _, _, _ = systems["car"]
    options = {"u": [300.0, 50.0], "max_iter": 1}
    with pytest.raises(gm.NewtonConvergenceError) as expected:
        gm.simulate(system, q0, None, 2.0, 0.5, backend="python", **options)
    with pytest.raises(
        gm.NewtonConvergenceError, match=r"simulate \(midpoint\): .* at step 0 \(t = 0.*residual"
    ) as info:
        gm.simulate(system, q0, None, 2.0, 0.5, backend="compiled", **options)
    assert str(info.value) == str(expected.value)
    assert (info.value.step, info.value.time, info.value.residual) == (
        expected.value.step,
        expected.value.time,
        expected.value.residual,
    )


def test_the_backend_vocabulary(systems):
    system, q0, v0, T, h, u = systems["sleigh"]
    with pytest.raises(gm.GeomechInputError, match="backend must be one of \\('auto', 'compiled', 'python'\\)"):
        gm.simulate(system, q0, v0, T, h, u=u, backend="gpu")
    with pytest.warns(DeprecationWarning, match="simulate\\(backend='c'\\) is deprecated: use backend='compiled'"):
        old = gm.simulate(system, q0, v0, T, h, u=u, backend="c")
    np.testing.assert_array_equal(old.z, gm.simulate(system, q0, v0, T, h, u=u, backend="compiled").z)
    # a cached library is used by "auto" at once
    np.testing.assert_array_equal(gm.simulate(system, q0, v0, T, h, u=u).z, old.z)


def test_a_short_first_run_is_the_python_loop_and_compiles_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path))
    monkeypatch.setattr(compiled, "_LOADED", {})
    system = make_car()
    q0 = system.configuration([0.0, 0.0, 0.3, 0.2])
    auto = gm.simulate(system, q0, None, 0.2, 0.02, u=INPUT)
    expected = gm.simulate(system, q0, None, 0.2, 0.02, u=INPUT, backend="python")
    np.testing.assert_array_equal(auto.z, expected.z)  # the reference's steps, bit for bit
    np.testing.assert_array_equal(auto.newton_iterations, expected.newton_iterations)
    assert not compiled._BUILDS and not list(tmp_path.glob("*.so"))


def test_first_use_compiles_in_the_background_and_switches(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path))
    monkeypatch.setattr(compiled, "_LOADED", {})
    monkeypatch.setattr(compiled, "COMPILE_SECONDS", {level: (1e-6, 0.0) for level in compiled.COMPILE_SECONDS})
    system = make_car()
    q0 = system.configuration([0.0, 0.0, 0.3, 0.2])

    def progress(i, n):  # hold the run at step 20 until the background compile is done
        if i == 20:
            for build in list(compiled._BUILDS.values()):
                build.result()

    with caplog.at_level(logging.INFO, logger="geomech"):
        auto = gm.simulate(system, q0, None, 1.2, 0.02, u=INPUT, progress=progress)
    expected = gm.simulate(system, q0, None, 1.2, 0.02, u=INPUT, backend="python")
    compiled_run = gm.simulate(system, q0, None, 1.2, 0.02, u=INPUT, backend="compiled")
    assert relative_difference(auto.z, expected.z) < 1e-12
    # steps 0..19 by the Python loop (Newton's iterations), the rest by the library (the chord's)
    np.testing.assert_array_equal(auto.newton_iterations[:20], expected.newton_iterations[:20])
    np.testing.assert_array_equal(auto.newton_iterations[20:], compiled_run.newton_iterations[20:])
    assert any(r.getMessage().startswith("compiling forced midpoint for ") for r in caplog.records)


def test_without_a_working_compiler(tmp_path, monkeypatch):
    """backend="compiled" says what failed and the way out; "auto" warns once and runs in Python."""
    monkeypatch.setenv("GEOMECH_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", "/bin/false")
    monkeypatch.setattr(compiled, "_LOADED", {})
    monkeypatch.setattr(compiled, "COMPILE_SECONDS", {level: (1e-6, 0.0) for level in compiled.COMPILE_SECONDS})
    system = make_car()
    q0 = system.configuration([0.0, 0.0, 0.3, 0.2])
    with pytest.raises(compiled.CompilerUnavailable, match="backend='python'"):
        gm.simulate(system, q0, None, 1.0, 0.02, u=INPUT, backend="compiled")

    def progress(i, n):  # wait for the background compile to fail
        if i == 10:
            for build in list(compiled._BUILDS.values()):
                with pytest.raises(compiled.CompilerUnavailable):
                    build.result()

    with pytest.warns(
        gm.GeomechWarning, match="(?s)compiling forced midpoint for .* failed .* running the Python loop"
    ):
        auto = gm.simulate(system, q0, None, 1.0, 0.02, u=INPUT, progress=progress)
    expected = gm.simulate(system, q0, None, 1.0, 0.02, u=INPUT, backend="python")
    np.testing.assert_array_equal(auto.z, expected.z)


def test_the_library_key_follows_the_inputs(systems):
    """The forced library of a system is keyed by its kernels: the same system built again has the
    same key, other actuators another, and neither is the Hamiltonian library's."""

    def key(system, method="midpoint"):
        return compiled.method_source(forced_problem(system), ForcedMethod(method), "chord").key

    car = systems["car"][0]
    assert key(make_car()) == key(car) != key(car, "gauss2")
    assert key(make_car(actuators=[gm.FrameForce("rear_axle", "x", limit=300)])) != key(car)
    assert key(car) != compiled.method_source(gm.OptimalControlProblem(car), "midpoint", "chord").key


@pytest.mark.parametrize("name, inline", [("midpoint", True), ("rk4", True), ("stormer-verlet", False)])
def test_the_forced_c_compiles_without_warnings(tmp_path, monkeypatch, name, inline):
    """The driver with inputs (NU > 0) and its kernel templates compile under -Werror -Wall
    -Wextra, inlined and in translation units of their own."""
    cc = compiled.compiler()
    if not cc:
        pytest.skip("no C compiler")
    if not inline:
        monkeypatch.setattr(compiled, "INLINE_LIMIT", 0)
        monkeypatch.setattr(compiled, "SPLIT_LIMIT", 500)
        monkeypatch.setattr(compiled, "O2_LIMIT", 1000)
    source = compiled.method_source(forced_problem(make_car()), ForcedMethod(name), "chord")
    assert source.nu == 2 and (len(source.units) > 1 or inline)
    assert_compiles_without_warnings(source.units, cc, tmp_path)
