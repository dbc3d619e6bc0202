"""The compiled real-time iteration: the stage functions (:mod:`.stage`) generated as C by casadi,
the driver ``rti.c`` beside this module (the horizon's linearisation and its QP, solved by HPIPM),
compiled once per system and method into the cache of :mod:`geomech.compiled` and called through
ctypes: one C call per iteration, whatever the horizon.

HPIPM and BLASFEO are the libraries casadi ships (``casadi/libhpipm.so``, its headers in
``casadi/include``); the driver uses HPIPM's own C interface, not casadi's ``conic`` wrapper of
it (which, in the casadi installed here, prints the QP's data on every call: 7 ms for a 75-step
horizon of the two-wheel cart, against 0.3 ms for the solve).
"""

from __future__ import annotations

import ctypes
import hashlib
import weakref
from pathlib import Path

import casadi as ca
import numpy as np

from ..compiled import build, settings
from ..compiled.build import CompilerUnavailable
from ..integrators.base import NEWTON_FLOOR, NEWTON_TOL

__all__ = ["CompiledIteration", "available", "INFO_FIELDS", "QP_STATUS"]

_DRIVER = Path(__file__).with_name("rti.c")
_CASADI = Path(ca.__file__).resolve().parent
#: the fields of the driver's info array (the enum in rti.c), in order
INFO_FIELDS = (
    "qp_status",
    "qp_iterations",
    "newton_iterations",
    "newton_max",
    "defect",
    "res_stat",
    "res_eq",
    "res_ineq",
    "res_comp",
    "slack",
    "stage",
    "cold_restarts",
)
#: HPIPM's return values, and the driver's own -1
QP_STATUS = {
    0: "solved",
    1: "QP iteration budget reached",
    2: "QP step too small",
    3: "NaN in the QP",
    4: "inconsistent QP equalities",
    -1: "the forced step's Newton iteration failed",
}
#: Newton iterations per stage before the driver gives up
NEWTON_MAX = 20
_ORDER = ("newton", "guess", "sens", "track", "bounds", "retract", "velocity")
_LIBRARIES: dict = {}


def available() -> str:
    """``""`` if the compiled iteration can be built here, else why not."""
    if not settings.compiler():
        return "no C compiler (set CC)"
    if not (_CASADI / "include" / "hpipm_d_ocp_qp_ipm.h").exists() or not list(_CASADI.glob("libhpipm.so*")):
        return f"casadi at {_CASADI} does not ship HPIPM (libhpipm.so and its headers)"
    return ""


def _source(functions) -> str:
    """One translation unit: casadi's C of the stage functions, then the sizes and ``rti.c``."""
    cg = ca.CodeGenerator("gm_mpc.c", {"with_header": False, "casadi_real": "double", "casadi_int": "long long int"})
    for name in _ORDER:
        f = getattr(functions, name)
        args = f.sx_in()
        cg.add(ca.Function(f"gm_{name}", args, [ca.densify(o) for o in f.call(args)], {"cse": True}))
    ng = functions.bounds.size1_out(0)
    defines = {
        "GM_NQ": functions.nq,
        "GM_NK": functions.k,
        "GM_NM": functions.m,
        "GM_NX": functions.nx,
        "GM_NW": functions.nw,
        "GM_NG": ng,
        "GM_NE": functions.ne,
    }
    head = "".join(f"#define {k} {v}\n" for k, v in defines.items())
    generated = cg.dump()
    return (
        '#pragma GCC diagnostic push\n#pragma GCC diagnostic ignored "-Wunused-parameter"\n'
        + generated
        + "#pragma GCC diagnostic pop\n"
        + head
        + _DRIVER.read_text()
    )


class _Library:
    """A loaded library: its entry points with their ctypes signatures."""

    def __init__(self, path):
        loaded = build._load_cached(path, "gm_mpc_iterate")
        if loaded is None:
            raise CompilerUnavailable(f"the compiled MPC library {path} could not be loaded")
        self.library, _, self.fd = loaded
        lib = self.library
        P = ctypes.c_void_p
        self.create = lib.gm_mpc_create
        self.create.restype = P
        self.create.argtypes = [ctypes.c_long] + [P] * 7
        self.free = lib.gm_mpc_free
        self.free.restype = None
        self.free.argtypes = [P]
        self.measure = lib.gm_mpc_measure
        self.measure.restype = ctypes.c_int
        self.measure.argtypes = [P, P, P, P]
        self.iterate = lib.gm_mpc_iterate
        self.iterate.restype = ctypes.c_long
        self.iterate.argtypes = [P, P, P, P, P, P, P, ctypes.c_double, ctypes.c_long, ctypes.c_long, P]


def _library(functions) -> _Library:
    text = _source(functions)
    flags = (f"-I{_CASADI / 'include'}",)
    libraries = (f"-L{_CASADI}", "-lhpipm", "-lblasfeo", f"-Wl,-rpath,{_CASADI}")
    key = hashlib.sha256("\0".join([text, *flags, *libraries, *settings.CFLAGS, ca.__version__]).encode()).hexdigest()
    if key in _LIBRARIES:
        return _LIBRARIES[key]
    path = settings.cache_dir() / f"mpc-{key[:20]}.so"
    if not path.exists():
        build._compile([("gm_mpc.c", text, "-O2")], settings.compiler(), path, flags=flags, libraries=libraries)
    _LIBRARIES[key] = _Library(path)
    return _LIBRARIES[key]


def _pointer(a):
    return a.ctypes.data


class CompiledIteration:
    """One real-time iteration per call (``rti.c``) for a horizon of ``N`` steps with the weights
    ``Q`` ``(ne, ne)`` (tracking error), ``R`` ``(m, m)`` and the bounds of ``functions``.

    :meth:`iterate` works in place on the plan (``X`` ``(N+1, nq+k)``, ``U`` ``(N, m)``, ``W``
    ``(N, nw)``, C-contiguous float arrays) and returns ``(status, info)``: ``status`` 0 when the QP
    was solved and the plan moved, else a key of :data:`QP_STATUS` (the plan left as it came);
    ``info`` a dict of :data:`INFO_FIELDS`."""

    def __init__(
        self,
        functions,
        N,
        Q,
        R,
        u_lower,
        u_upper,
        qp_tol=1e-6,
        soft=(1e4, 1e2),
        mode=1,
        warm_start=1,
        warm_min=1e-6,
        hot_iterations=8,
    ):
        self.library = _library(functions)
        self.N = int(N)
        f = lambda a: np.ascontiguousarray(np.asarray(a, float).T)  # noqa: E731  (column-major)
        self._keep = [
            f(Q),
            f(R),
            np.asarray(u_lower, float).copy(),
            np.asarray(u_upper, float).copy(),
            np.concatenate([functions.lower, [0.0]]),
            np.concatenate([functions.upper, [0.0]]),
            np.array(
                [
                    NEWTON_TOL,
                    NEWTON_FLOOR,
                    NEWTON_MAX,
                    qp_tol,
                    soft[0],
                    soft[1],
                    mode,
                    warm_start,
                    warm_min,
                    hot_iterations,
                ],
                float,
            ),
        ]
        self.memory = self.library.create(self.N, *(_pointer(a) for a in self._keep))
        if not self.memory:
            raise MemoryError(f"the compiled MPC could not allocate its memory for a horizon of {N} steps")
        self._finalizer = weakref.finalize(self, self.library.free, self.memory)
        self.info = np.zeros(len(INFO_FIELDS))

    def measure(self, q, v, out):
        """``out[nq:] = Pi(q) v`` (``out`` ``(nq + k,)``, its first ``nq`` entries already ``q``)."""
        self.library.measure(self.memory, _pointer(q), _pointer(v), out.ctypes.data + 8 * len(q))

    def iterate(self, X, U, W, Xref, Uref, P, h, extend, qp_iterations):
        P = np.ascontiguousarray(P, float)
        status = self.library.iterate(
            self.memory,
            _pointer(X),
            _pointer(U),
            _pointer(W),
            _pointer(Xref),
            _pointer(Uref),
            _pointer(P),
            float(h),
            int(bool(extend)),
            int(qp_iterations),
            _pointer(self.info),
        )
        return int(status), dict(zip(INFO_FIELDS, self.info.tolist()))
