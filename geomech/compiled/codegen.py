"""The C of a compiled method: casadi's generated functions, the driver that loops over the steps
and the kernels (``driver.c`` and the kernel templates beside this module, filled by
:func:`fill`), the split into translation units, and the digests of what shapes the code.

The driver (``driver.c``) iterates each kernel until the stopping rule holds (a loop with an
early exit, which a fixed unrolling inside ``mapaccum`` cannot have: it does the 3 to 6
iterations a step needs, not the worst case; and it saves casadi's per-call overhead, 0.2 us a
step, a quarter of a sleigh step). Its ``gm_converged`` is the rule of
:func:`geomech.integrators.base.converged` (the tests evaluate both on a grid of values)::

    |r_j| <= tol   or   (|r_j| <= NEWTON_FLOOR and |r_j| > |r_{j-1}| / 2)

on ``|r|``, the inf-norm relative to ``max(1, |z0|_inf)`` (in C a loop of comparisons, where
casadi's ``mmax`` calls libm's ``fmax`` per entry, a fifth of a sleigh step). For the chord a
stall counts only if some iteration contracted the residual by ``CHORD_STALL`` or more: a
residual that stalls after contracting fast is round-off, one that contracts slowly is not yet
converged; the chord gives a step up when an iteration above ``NEWTON_FLOOR`` contracts by less
than ``CHORD_SLOW``. Where an iteration contracts the residual by less than ``CHORD_ACCELERATE``
the rest of the step's iterations are accelerated (Anderson acceleration of depth 2,
``gm_anderson``: the next iterate from the last three and their chord steps): on a Lie group the
chord matrix misses the step's own rotation of the momenta (``h ad_v^T``), a complex pair of the
iteration's error operator that a depth-2 extrapolation removes (the fast-spinning SE(2)
sleigh: 12 iterations per step with the plain chord, 6 with it; the paper's experiment on R^3
never triggers it). A chord iterate that passes gets one more correction: the chord converges
linearly, so the accepted residual sits near the tolerance, where Newton's last iterate lies far
below it; without it the midpoint method kept the paper's ``phi_d`` only to 5e-13 instead of
3e-15. A step that does not converge in ``max_iter`` iterations, or whose state is not finite,
stops the call (the runner redoes it by the Python reference). The driver also writes
``det(G_D) / trace(G_D)^k`` of each state, a lower bound of ``1 / cond(G_D)``.

With the Jacobian (shooting's flow) the driver multiplies each kernel's step Jacobian over the
kernels and steps (``gm_chain``: a dense elimination with partial pivoting, or the kernel's own
``step_jacobian``), and with ``newton="newton"`` on large kernels each step iterates with the
previous step's ``dr/dw`` as factored by ``gm_chain`` (``FLOW_REUSE``; Newton's own Jacobian
only for the first step, or where that contracts by less than ``CHORD_SLOW``).

Translation units (:func:`_split`): small code (at most ``O2_LIMIT`` bytes) in one unit at
``-O2`` (the sleigh: the paper experiment's 0.47 us per midpoint step); larger code is split,
each generated function over ``SPLIT_LIMIT`` bytes in a unit of its own, compiled in parallel,
at ``-O1`` (on a 15k-instruction gradient 2/3 of ``-O2``'s compile time, the same speed), at
``-O0`` if it runs once per step only (the projected map's chord matrix) or is over
``O0_LIMIT`` bytes (gcc's register allocation at ``-O1`` is superlinear in a function's size:
0.33 MB took 4 s, 1.6 MB over 100 s; at ``-O0`` 2 s, 12 s on a busy machine; ``-O0`` code runs
2.3x slower).
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import casadi as ca
import numpy as np

from ..integrators import base
from . import settings
from .settings import _LOCK

#: the modules whose source shapes the generated code (with the serialized kernels: the cache key);
#: a package stands for its Python and C files
_SOURCES = ("compiled", "control.py", "discretization.py", "forced.py", "integrators")
#: the C files of the driver and its kernel templates, beside this module
_HERE = Path(__file__).resolve().parent
_TEMPLATES: dict = {}
_PLACEHOLDER = re.compile(r"@([A-Z0-9_]+)@")


def _source_digest() -> str:
    """sha256 of :data:`_SOURCES` (computed once per process): the ``*.py`` and ``*.c`` files of
    each package, each module's bytes."""
    with _LOCK:
        if not _DIGEST:
            digest = hashlib.sha256()
            root = _HERE.parent
            for name in _SOURCES:
                path = root / name
                files = sorted([*path.glob("*.py"), *path.glob("*.c"), *path.glob("*.h")]) if path.is_dir() else [path]
                for file in files:
                    digest.update(file.name.encode() + b"\0" + file.read_bytes() + b"\0")
            _DIGEST.append(digest.hexdigest())
        return _DIGEST[0]


_DIGEST: list = []


def template(name: str) -> str:
    """The text of the C file ``name`` beside this module (read once per process)."""
    with _LOCK:
        if name not in _TEMPLATES:
            _TEMPLATES[name] = (_HERE / name).read_text()
        return _TEMPLATES[name]


def fill(text: str, **values) -> str:
    """``text`` with each placeholder ``@NAME@`` replaced by ``str(values[NAME])``, in one pass
    (a value's own text is not searched again). A placeholder without a value, or a value
    without a placeholder, is a KeyError: the C files and this module name the same holes."""
    used = set(_PLACEHOLDER.findall(text))
    missing, unused = used - set(values), set(values) - used
    if missing or unused:
        raise KeyError(
            f"C template placeholders without values {sorted(missing)}, values without placeholders {sorted(unused)}"
        )
    return _PLACEHOLDER.sub(lambda m: str(values[m.group(1)]), text)


def _function_digest(ocp, f: ca.Function) -> str:
    """sha256 of ``f``'s serialized form, once per function object and problem (the kernels of a
    composition are its parts' kernels: each is serialized once)."""
    digests = ocp.__dict__.setdefault("_compiled_cache", {}).setdefault("digests", {})
    with _LOCK:
        if id(f) not in digests:
            digests[id(f)] = (f, hashlib.sha256(f.serialize().encode()).hexdigest())  # f kept: its id stays its own
        return digests[id(f)][1]


def _basis_digest(ocp) -> str:
    """sha256 of the serialized ``G_D(q)`` that ``basis_g`` is made of (cached on the problem)."""
    cache = ocp.__dict__.setdefault("_compiled_cache", {})
    with _LOCK:
        if "G_D" not in cache:
            G_D = ca.Function("G_D", [ocp.system.robot.q], [ocp.system.distribution.G_D])
            cache["G_D"] = hashlib.sha256(G_D.serialize().encode()).hexdigest()
        return cache["G_D"]


def _level(size: int) -> str:
    """The optimisation level of ``size`` bytes of C in one unit (see the module docstring)."""
    return "-O2" if size <= settings.O2_LIMIT else "-O1" if size <= settings.O0_LIMIT else "-O0"


def casadi_code(functions) -> str:
    """casadi's C for ``functions`` (static functions, no header), between pragmas that silence
    the one warning of ``-Wall -Wextra`` it has: casadi's functions take the whole calling
    convention (work arrays, memory) whether or not they use it (``-Wunused-parameter``). The
    driver after it compiles without warnings."""
    generator = ca.CodeGenerator("gm_kernels.c", {"with_header": False, "with_export": False})
    for f in functions:
        generator.add(f)
    return (
        '#pragma GCC diagnostic push\n#pragma GCC diagnostic ignored "-Wunused-parameter"\n'
        + generator.dump()
        + "#pragma GCC diagnostic pop\n"
    )


def _driver(pieces, functions, nz, k, mode, jacobian=False, entry="gm_run", nu=0) -> str:
    """The C driver (``driver.c``) for the kernels' functions ``pieces`` (``[(kernel_functions(...),
    fraction), ...]``) and all the generated ``functions`` (for the work-space sizes): one
    kernel block per kernel (``kernel_implicit.c`` or ``kernel_explicit.c``, with its
    ``chain_*.c`` step Jacobian if ``jacobian``), the entry point named ``entry``; ``k`` is the
    size of ``G_D`` (the metric ``basis_g`` writes), ``nu`` the inputs per step that the kernels
    take after the state of size ``nz`` (the forced equations; 0 for Hamilton's)."""
    if jacobian and nu:
        raise ValueError("the step Jacobians are chained for states without inputs only (nu = 0)")
    sizes = np.array([(f.sz_arg(), f.sz_res(), f.sz_iw(), f.sz_w()) for f in functions])  # (arg, res, iw, w)
    nw = max([p.get("nw", 0) for p, _ in pieces] + [1])
    nj = max([p.get("nj", 0) for p, _ in pieces] + [1])
    flag = {False: "0", True: "1"}
    kernels, declarations, frees = [], [], []
    for index, (p, fraction) in enumerate(pieces):
        implicit = "guess" in p
        # Newton with the Jacobian library's factored dr/dw: the next step iterates with it
        reuse = bool(settings.FLOW_REUSE and jacobian and mode == "newton" and "sens" in p and implicit)
        chain = ""
        if jacobian and implicit and "sens" in p:
            chain = fill(template("chain_implicit.c"), K=index, KNW=p["nw"], REUSE=flag[reuse])
        elif jacobian:
            chain = fill(
                template("chain_explicit.c"),
                K=index,
                SENS_ARGS="w; arg[1] = za; arg[2] = &hk" if implicit else "za; arg[1] = &hk",
            )
        if implicit:
            declarations.append(
                f"  double piv{index}[{p['nw']}], *lu{index} = {'(double*) malloc(sizeof(double) * ' + str(p['nw'] * p['nw']) + ')' if reuse else 'NULL'};\n"
                f"  int have{index} = 0;\n"
            )
            frees.append(f"lu{index}")
            kernels.append(
                fill(
                    template("kernel_implicit.c"),
                    K=index,
                    KNW=p["nw"],
                    FRAC=repr(float(fraction)),
                    CHORD=flag[mode == "chord"],
                    REUSE=flag[reuse],
                    SLOW=repr(settings.CHORD_SLOW),
                    ACCEL=repr(settings.CHORD_ACCELERATE),
                    JAC=flag[jacobian],
                    CHAIN=chain,
                )
            )
        else:
            kernels.append(fill(template("kernel_explicit.c"), K=index, FRAC=repr(float(fraction)), CHAIN=chain))
    return fill(
        template("driver.c"),
        N2=nz,
        NU=nu,
        KD=k,
        STALL=repr(base.CHORD_STALL),
        NW=nw,
        NJ=nj,
        ARG=max(sizes[:, 0].max(), 5),
        RES=max(sizes[:, 1].max(), 4),
        IW=sizes[:, 2].max(),
        W=sizes[:, 3].max(),
        KERNELS="".join(kernels),
        JAC=flag[jacobian],
        DECLARATIONS="".join(declarations),
        FREES="".join(f" free({name});" for name in frees),
        ENTRY=entry,
    )


_FUNCTION = re.compile(
    r"^/\* (?P<name>[^:\n]*):[^\n]*\*/\nstatic int (?P<symbol>casadi_f\d+)\((?P<args>[^)]*)\) \{\n"
    r"(?P<body>.*?)^\}\n",
    re.M | re.S,
)


_DEFINITION = re.compile(r"^(?!static |#|/\*| |\t)([A-Za-z_][^;{]*\))\s*\{", re.M)


def _split(code: str, once_per_step: set):
    """``code`` as translation units ``[(file name, C, level), ...]``: each generated function
    larger than :data:`SPLIT_LIMIT` bytes in a unit of its own (at ``-O0`` if it is evaluated once
    per step, ``once_per_step`` names them, or larger than :data:`O0_LIMIT`, else ``-O1``), the
    rest (with the driver) in
    ``gm.c``. Each unit repeats the generated preamble (macros, constants, helpers, made
    ``static`` in the split units). None if the code is not in the expected form."""
    matches = [m for m in _FUNCTION.finditer(code)]
    if not matches:
        return None
    preamble = code[: matches[0].start()]
    # the preamble's helpers and constants, static in each unit, are used by some units only
    helpers = (
        '#pragma GCC diagnostic ignored "-Wunused-function"\n'
        '#pragma GCC diagnostic ignored "-Wunused-const-variable"\n'
        + _DEFINITION.sub(lambda m: "static " + m.group(0), preamble)
    )
    units, kept, last = [], [], 0
    for m in matches:
        if len(m.group(0)) <= settings.SPLIT_LIMIT or re.search(r"\bcasadi_f\d+\(", m.group("body")):
            continue  # small, or calls other generated functions (static in gm.c)
        level = "-O0" if m.group("name") in once_per_step or len(m.group(0)) > settings.O0_LIMIT else "-O1"
        unit = f"gm_{m.group('symbol')}.c"
        units.append((unit, helpers + m.group(0).replace("static int ", "int ", 1), level))
        kept.append(code[last : m.start()])
        kept.append(f"int {m.group('symbol')}({m.group('args')});\n")
        last = m.end()
    if not units:
        return None
    kept.append(code[last:])
    main = "".join(kept)
    return [("gm.c", main, "-O1" if len(main) > settings.O2_LIMIT else "-O2")] + units


def _once_per_step(pieces) -> set:
    """Names of the functions that only the kernels' predictors call (evaluated once per step;
    the step Jacobians of a library for shooting are not among them: they are a large part of
    its step, and -O0 code runs 2.3x slower)."""

    def callees(f, seen):
        if f.name() in seen:
            return seen
        seen.add(f.name())
        if f.is_a("MXFunction"):
            for i in range(f.n_instructions()):
                if f.instruction_id(i) == ca.OP_CALL:
                    callees(f.instruction_MX(i).which_function(), seen)
        return seen

    step, loop = set(), set()
    for p, _ in pieces:
        for role, f in p.items():
            if isinstance(f, ca.Function):
                callees(f, step if role == "guess" else loop)
    return step - loop
