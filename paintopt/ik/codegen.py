"""Compile a CasADi Function to C once, cache the shared library on disk, call it via ctypes.

Calling a CasADi Function from Python costs ~77 us of argument conversion, more than the
whole Gauss-Newton solve once compiled. So the function is C-generated
(``casadi.CodeGenerator``), compiled with the system C compiler into
``~/.cache/paintopt/ik/<name>_<hash>.so`` (``PAINTOPT_CACHE`` overrides the folder; the hash
covers the generated C source, so a different model or setting gives a new file), and called
through ctypes with preallocated buffers (a few us). Without a compiler, or if compiling fails,
:class:`FastFunction` falls back to the CasADi virtual machine (same numbers, slower).
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

log = logging.getLogger(__name__)

_P = ctypes.POINTER(ctypes.c_double)


def cache_dir() -> Path:
    """Folder of compiled IK code: ``$PAINTOPT_CACHE/ik`` or ``~/.cache/paintopt/ik``."""
    root = os.environ.get("PAINTOPT_CACHE")
    return (Path(root) if root else Path.home() / ".cache" / "paintopt") / "ik"


def find_compiler() -> str | None:
    """The C compiler to use (``$CC``, else cc / gcc / clang on PATH), or None."""
    for cc in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cc and shutil.which(cc):
            return cc
    return None


def compiled_library(fn: ca.Function, *, compile_if_missing: bool = True, flags: tuple[str, ...] = ("-O2",)) -> Path | None:
    """Path of the cached shared library of ``fn`` (compiling it if needed and allowed).

    Returns None if it is not cached and cannot or may not be compiled.
    """
    name = fn.name()
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        cg.add(fn)
        cg.generate(tmp + os.sep)
        src = Path(tmp, f"{name}.c").read_text()
    digest = hashlib.sha256((src + "|" + " ".join(flags)).encode()).hexdigest()[:16]
    target = cache_dir() / f"{name}_{digest}.so"
    if target.is_file():
        return target
    if not compile_if_missing:
        return None
    cc = find_compiler()
    if cc is None:
        log.warning("no C compiler found: IK function %s runs in the CasADi VM (slower)", name)
        return None
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        c_file = Path(tmp, f"{name}.c")
        c_file.write_text(src)
        so = Path(tmp, target.name)
        cmd = [cc, *flags, "-shared", "-fPIC", "-o", str(so), str(c_file), "-lm"]
        try:
            subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=600)
        except (OSError, subprocess.SubprocessError) as exc:
            detail = getattr(exc, "stderr", "") or str(exc)
            log.warning("compiling IK function %s failed (%s): using the CasADi VM", name, detail.strip()[:200])
            return None
        os.replace(so, target)  # atomic: concurrent processes never load a half-written file
    log.info("compiled IK function %s -> %s", name, target)
    return target


class FastFunction:
    """A dense-input, dense-output CasADi Function callable with numpy arrays at C speed.

    Args:
        fn: the function (all inputs and outputs dense).
        jit: compile to C (cached); False = always the CasADi VM.
        compile_if_missing: with ``jit``, compile if no cached library exists; False = use a
            cached one only (e.g. in tests).

    Not thread-safe: one instance owns one set of work buffers.
    """

    def __init__(self, fn: ca.Function, *, jit: bool = True, compile_if_missing: bool = True) -> None:
        self.fn = fn
        self.n_in = fn.n_in()
        self.n_out = fn.n_out()
        self.in_sizes = [fn.sparsity_in(i).numel() for i in range(self.n_in)]
        self.out_shapes = [fn.sparsity_out(i).shape for i in range(self.n_out)]
        for i in range(self.n_in):
            if not fn.sparsity_in(i).is_dense():
                raise ValueError(f"{fn.name()}: input {i} is not dense")
        for i in range(self.n_out):
            if not fn.sparsity_out(i).is_dense():
                raise ValueError(f"{fn.name()}: output {i} is not dense")
        self.library = compiled_library(fn, compile_if_missing=compile_if_missing) if jit else None
        self.compiled = self.library is not None
        if self.compiled:
            self._bind()

    def _bind(self) -> None:
        lib = ctypes.CDLL(str(self.library))
        self._lib = lib  # keep it loaded
        self._c = getattr(lib, self.fn.name())
        self._c.restype = ctypes.c_int
        self._in = [np.zeros(n) for n in self.in_sizes]
        self._out = [np.zeros(int(np.prod(s))) for s in self.out_shapes]
        sz_arg, sz_res = self.fn.sz_arg(), self.fn.sz_res()
        self._w = np.zeros(max(self.fn.sz_w(), 1))
        self._iw = np.zeros(max(self.fn.sz_iw(), 1), dtype=np.int64)
        self._arg = (_P * sz_arg)(*([a.ctypes.data_as(_P) for a in self._in] + [None] * (sz_arg - self.n_in)))
        self._res = (_P * sz_res)(*([r.ctypes.data_as(_P) for r in self._out] + [None] * (sz_res - self.n_out)))
        self._wp = self._w.ctypes.data_as(_P)
        self._iwp = self._iw.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong))

    def bind(self, inputs: list[np.ndarray], outputs: list[np.ndarray]) -> "BoundCall | None":
        """A call that reads ``inputs`` and writes ``outputs`` in place (float64, C-contiguous, of
        the functions' sizes, column-major contents), without per-call conversions or copies;
        None if not compiled. Each bound call has its own work buffers."""
        if not self.compiled:
            return None
        return BoundCall(self, inputs, outputs)

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        """Evaluate; every input flattened column-major; outputs as (rows, cols) arrays (copies)."""
        if not self.compiled:
            outs = self.fn(*[np.asarray(a, dtype=float).reshape(-1, order="F") for a in args])
            outs = outs if isinstance(outs, (list, tuple)) else [outs]
            return [np.array(o).reshape(s, order="F") for o, s in zip(outs, self.out_shapes)]
        for buf, a in zip(self._in, args):
            buf[:] = np.asarray(a, dtype=float).reshape(-1, order="F")
        if self._c(self._arg, self._res, self._iwp, self._wp, 0) != 0:
            raise RuntimeError(f"compiled {self.fn.name()} returned an error")
        return [o.reshape(s, order="F").copy() for o, s in zip(self._out, self.out_shapes)]


class BoundCall:
    """:meth:`FastFunction.bind`: the compiled function on fixed arrays; ``call()`` evaluates."""

    def __init__(self, fast: FastFunction, inputs: list[np.ndarray], outputs: list[np.ndarray]) -> None:
        fn = fast.fn
        if len(inputs) != fast.n_in or len(outputs) != fast.n_out:
            raise ValueError(f"{fn.name()}: {fast.n_in} inputs and {fast.n_out} outputs expected")
        for a, n in zip([*inputs, *outputs], [*fast.in_sizes, *(int(np.prod(s)) for s in fast.out_shapes)]):
            if a.dtype != np.float64 or not a.flags.c_contiguous or a.size != n:
                raise ValueError(f"{fn.name()}: bound arrays must be float64, C-contiguous, of the right size")
        self._keep = (fast, list(inputs), list(outputs))
        lib = ctypes.CDLL(str(fast.library))
        self._lib = lib
        self._c = getattr(lib, fn.name())
        self._c.restype = ctypes.c_int
        sz_arg, sz_res = fn.sz_arg(), fn.sz_res()
        self._w = np.zeros(max(fn.sz_w(), 1))
        self._iw = np.zeros(max(fn.sz_iw(), 1), dtype=np.int64)
        self._args = (
            (_P * sz_arg)(*([a.ctypes.data_as(_P) for a in inputs] + [None] * (sz_arg - len(inputs)))),
            (_P * sz_res)(*([r.ctypes.data_as(_P) for r in outputs] + [None] * (sz_res - len(outputs)))),
            self._iw.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong)),
            self._w.ctypes.data_as(_P),
            0,
        )
        self._name = fn.name()

    def call(self) -> None:
        if self._c(*self._args) != 0:
            raise RuntimeError(f"compiled {self._name} returned an error")
