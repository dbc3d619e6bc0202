"""The direct method's NLP compiled to C and cached: casadi's generated code of IPOPT's functions.

casadi writes the C of every function an NLP solver evaluates (objective, constraints, their
gradient and Jacobian, the Hessian of the Lagrangian: ``generate_dependencies``); compiled into a
shared library, ``nlpsol`` loads it in place of the virtual machine. The NLP of a transcription
depends on the system, the number of steps, the free joints and the bounded speeds, not on the
goal, the horizon or the bounds' values (parameters and bounds of the solve), so a library serves
every problem of that shape. It is cached under :func:`geomech.compiled.cache_dir` by the sha256 of
the NLP's serialized casadi function, compiled by the compile process of
:mod:`geomech.compiled.build` (atomic install with a sha256 record), and loaded only from bytes that
match the record (through an in-memory copy, as the compiled integrators are).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import casadi as ca

from .compiled.build import CompilerUnavailable, _compile, _record_path, running_build, start_compile
from .compiled.settings import cache_dir, compiler

__all__ = ["library_key", "library_path", "load", "build", "worth_compiling", "COMPILE_AFTER_SECONDS"]

#: the optimisation level of the generated NLP (megabytes of C: -O1 compiles it in ~15 s)
LEVEL = "-O1"
#: casadi's generated functions exported although the compiled path builds with -fvisibility=hidden
EXPORT = '#define CASADI_SYMBOL_EXPORT __attribute__((visibility("default")))\n'
#: seconds of solves in the virtual machine of one NLP shape after which backend="auto" compiles its
#: library in the background: about a third of its compile (16 s for the parking car at 120 steps),
#: so a problem solved once never pays a compile and one solved again and again (a receding horizon)
#: soon runs compiled
COMPILE_AFTER_SECONDS = 5.0
_SPENT: dict = {}
#: descriptors of the in-memory copies of the libraries loaded (kept open: their /proc paths stay valid)
_OPEN = []
_FOLDER: list = []


def library_key(nlp_function: ca.Function) -> str:
    """The sha256 of the serialized NLP function ``(x, p) -> (f, g)`` and casadi's version."""
    return hashlib.sha256((ca.__version__ + EXPORT + LEVEL + nlp_function.serialize()).encode()).hexdigest()


def worth_compiling(key: str, seconds: float) -> bool:
    """Add ``seconds`` of a solve in the virtual machine to the shape ``key``'s account; True once
    (the first time the account reaches :data:`COMPILE_AFTER_SECONDS`)."""
    before = _SPENT.get(key, 0.0)
    _SPENT[key] = before + seconds
    return before < COMPILE_AFTER_SECONDS <= _SPENT[key]


def library_path(key: str) -> Path:
    return cache_dir() / "direct" / f"nlp-{key[:24]}.so"


def load(key: str, options: dict):
    """The solver of the cached library of ``key`` (IPOPT ``options``), or None where there is none
    (or it does not match its sha256 record, or a compile of it is still running)."""
    path = library_path(key)
    if running_build(path) is not None:
        return None
    try:
        data = path.read_bytes()
        recorded = _record_path(path).read_text().strip()
    except OSError:
        return None
    if recorded != hashlib.sha256(data).hexdigest():
        return None
    where = str(path)
    if hasattr(os, "memfd_create"):  # load the bytes checked, through a name casadi accepts (it wants *.so)
        fd = os.memfd_create(path.name)
        with os.fdopen(os.dup(fd), "wb") as f:
            f.write(data)
        _OPEN.append(fd)
        link = Path(_private_folder()) / f"{key[:24]}-{fd}.so"
        if not link.exists():
            link.symlink_to(f"/proc/{os.getpid()}/fd/{fd}")
        where = str(link)
    return ca.nlpsol("geomech_direct", "ipopt", where, options)


def _private_folder():
    """A folder of this process's own (removed at exit) for the names of the in-memory libraries."""
    if not _FOLDER:
        import atexit
        import shutil

        _FOLDER.append(tempfile.mkdtemp(prefix="geomech-nlp-"))
        atexit.register(shutil.rmtree, _FOLDER[0], True)
    return _FOLDER[0]


def build(solver: ca.Function, oracle: ca.Function, key: str, background: bool):
    """Compile the NLP ``oracle`` (``nlp: (x, p) -> (f, g)``) and the functions ``solver`` (an
    nlpsol of it) evaluates into the library of ``key``: in the
    background (returns at once; the next :func:`load` finds it) or in the foreground (waits).
    Raises CompilerUnavailable without a C compiler."""
    cc = compiler()
    if not cc:
        raise CompilerUnavailable("no C compiler found (set CC); the direct method runs without compiling")
    path = library_path(key)
    with tempfile.TemporaryDirectory() as folder:
        generator = ca.CodeGenerator("nlp.c", {})
        generator.add(oracle)
        for name in solver.get_function():  # the functions IPOPT evaluates: nlp_f, nlp_g, nlp_jac_g, nlp_hess_l, ...
            generator.add(solver.get_function(name))
        text = EXPORT + Path(generator.generate(folder + os.sep)).read_text()
    units = [("nlp.c", text, LEVEL)]
    if background:
        if running_build(path) is None:
            start_compile(units, cc, path, background=True)
        return None
    _compile(units, cc, path)
    return path
