"""Compile a CasADi Function to C once, cache the shared library on disk, call it via ctypes.

Calling a CasADi Function from Python costs ~77 us of argument conversion, more than the
whole Gauss-Newton solve once compiled. So the function is C-generated
(``casadi.CodeGenerator``), compiled with the system C compiler into
``~/.cache/paintopt/ik/<name>_<hash>.so`` (``PAINTOPT_CACHE`` overrides the folder; the hash
covers the generated C source, so a different model or setting gives a new file), and called
through ctypes with preallocated buffers (a few us). Without a compiler, or if compiling fails,
:class:`FastFunction` falls back to the CasADi virtual machine (same numbers, slower).

Building a large function and generating its C source just to hash it costs a few hundred ms;
:meth:`FastFunction.cached` skips both when the caller can name everything the function depends
on in a cheap ``key``: a small JSON file beside the library maps the key to it.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import logging
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable
from pathlib import Path

import casadi as ca
import numpy as np

from paintopt.exceptions import IKError

log = logging.getLogger(__name__)

_P = ctypes.POINTER(ctypes.c_double)


def cache_dir() -> Path:
    """Folder of compiled IK code: ``$PAINTOPT_CACHE/ik`` or ``~/.cache/paintopt/ik``."""
    root = os.environ.get("PAINTOPT_CACHE")
    if root:
        base = Path(root).expanduser()
        # a file on the way would only show up as a compiler error minutes later
        for p in (base, base / "ik"):
            if p.exists() and not p.is_dir():
                raise IKError(f"PAINTOPT_CACHE={root}: {p} is not a folder; point it at a folder (or unset it)")
        return base / "ik"
    return Path.home() / ".cache" / "paintopt" / "ik"


def find_compiler() -> str | None:
    """The C compiler to use (``$CC``, else cc / gcc / clang on PATH), or None."""
    for cc in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cc and shutil.which(cc):
            return cc
    return None


def compiled_library(
    fn: ca.Function, *, compile_if_missing: bool = True, flags: tuple[str, ...] = ("-O2",)
) -> Path | None:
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
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        log.warning("cannot create the IK code cache %s (%s): IK function %s runs in the CasADi VM (slower)",
                    target.parent, exc.strerror or exc, name)
        return None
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
        self._fn: ca.Function | None = fn
        self._build: Callable[[], ca.Function] | None = None
        self.name = fn.name()
        self.n_in = fn.n_in()
        self.n_out = fn.n_out()
        self.in_sizes = [fn.sparsity_in(i).numel() for i in range(self.n_in)]
        self.out_shapes = [fn.sparsity_out(i).shape for i in range(self.n_out)]
        #: work sizes of the generated C: sz_arg, sz_res, sz_iw, sz_w
        self.work_sizes: tuple[int, ...] = (fn.sz_arg(), fn.sz_res(), fn.sz_iw(), fn.sz_w())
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

    @classmethod
    def cached(
        cls,
        key: str,
        build: Callable[[], ca.Function],
        *,
        name: str,
        jit: bool = True,
        compile_if_missing: bool = True,
    ) -> "FastFunction":
        """Like ``FastFunction(build())``, but a library cached under ``key`` is loaded without
        calling ``build``.

        Args:
            key: a digest of everything ``build``'s function depends on (inputs, settings, the
                code that builds it); the same key must always mean the same function.
            build: makes the function, called only on a cache miss (or for :attr:`fn`).
            name: the function's name (its file names in the cache).
        """
        meta_file = cache_dir() / f"{name}_{key[:24]}.json"
        if jit:
            try:
                meta = json.loads(meta_file.read_text())
            except (OSError, ValueError):
                meta = None
            if meta and meta.get("key") == key and Path(meta.get("library", "")).is_file():
                fast = cls.__new__(cls)
                fast._fn, fast._build = None, build
                fast.name, fast.n_in, fast.n_out = meta["name"], meta["n_in"], meta["n_out"]
                fast.in_sizes = [int(n) for n in meta["in_sizes"]]
                fast.out_shapes = [tuple(int(d) for d in s) for s in meta["out_shapes"]]
                fast.work_sizes = tuple(int(n) for n in meta["work_sizes"])
                fast.library, fast.compiled = Path(meta["library"]), True
                fast._bind()
                return fast
        fast = cls(build(), jit=jit, compile_if_missing=compile_if_missing)
        if fast.compiled:
            meta = {"key": key, "name": fast.name, "n_in": fast.n_in, "n_out": fast.n_out,
                    "in_sizes": fast.in_sizes, "out_shapes": [list(s) for s in fast.out_shapes],
                    "work_sizes": list(fast.work_sizes), "library": str(fast.library)}
            tmp = meta_file.with_suffix(f".{os.getpid()}.tmp")
            try:
                tmp.write_text(json.dumps(meta))
                os.replace(tmp, meta_file)  # atomic: a concurrent reader sees the old file or the new
            except OSError as exc:
                log.debug("could not write %s: %s", meta_file, exc)
        return fast

    @property
    def fn(self) -> ca.Function:
        """The CasADi function (built on first use when loaded by :meth:`cached`)."""
        if self._fn is None:
            assert self._build is not None
            self._fn = self._build()
        return self._fn

    def _bind(self) -> None:
        lib = ctypes.CDLL(str(self.library))
        self._lib = lib  # keep it loaded
        self._c = getattr(lib, self.name)
        self._c.restype = ctypes.c_int
        self._in = [np.zeros(n) for n in self.in_sizes]
        self._out = [np.zeros(int(np.prod(s))) for s in self.out_shapes]
        sz_arg, sz_res, sz_iw, sz_w = self.work_sizes
        self._w = np.zeros(max(sz_w, 1))
        self._iw = np.zeros(max(sz_iw, 1), dtype=np.int64)
        self._arg = (_P * sz_arg)(*([a.ctypes.data_as(_P) for a in self._in] + [_P()] * (sz_arg - self.n_in)))
        self._res = (_P * sz_res)(*([r.ctypes.data_as(_P) for r in self._out] + [_P()] * (sz_res - self.n_out)))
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
            fn = self.fn
            outs = fn(*[np.asarray(a, dtype=float).reshape(-1, order="F").reshape(fn.sparsity_in(i).shape, order="F")
                        for i, a in enumerate(args)])
            outs = outs if isinstance(outs, (list, tuple)) else [outs]
            return [np.array(o).reshape(s, order="F") for o, s in zip(outs, self.out_shapes, strict=True)]
        for buf, a in zip(self._in, args, strict=True):
            buf[:] = np.asarray(a, dtype=float).reshape(-1, order="F")
        if self._c(self._arg, self._res, self._iwp, self._wp, 0) != 0:
            raise RuntimeError(f"compiled {self.name} returned an error")
        return [o.reshape(s, order="F").copy() for o, s in zip(self._out, self.out_shapes, strict=True)]


class BoundCall:
    """:meth:`FastFunction.bind`: the compiled function on fixed arrays; ``call()`` evaluates."""

    def __init__(self, fast: FastFunction, inputs: list[np.ndarray], outputs: list[np.ndarray]) -> None:
        name = fast.name
        if len(inputs) != fast.n_in or len(outputs) != fast.n_out:
            raise ValueError(f"{name}: {fast.n_in} inputs and {fast.n_out} outputs expected")
        for a, n in zip(
            [*inputs, *outputs], [*fast.in_sizes, *(int(np.prod(s)) for s in fast.out_shapes)], strict=True
        ):
            if a.dtype != np.float64 or not a.flags.c_contiguous or a.size != n:
                raise ValueError(f"{name}: bound arrays must be float64, C-contiguous, of the right size")
        self._keep = (fast, list(inputs), list(outputs))
        lib = ctypes.CDLL(str(fast.library))
        self._lib = lib
        self._c = getattr(lib, name)
        self._c.restype = ctypes.c_int
        sz_arg, sz_res, sz_iw, sz_w = fast.work_sizes
        self._w = np.zeros(max(sz_w, 1))
        self._iw = np.zeros(max(sz_iw, 1), dtype=np.int64)
        self._args = (
            (_P * sz_arg)(*([a.ctypes.data_as(_P) for a in inputs] + [_P()] * (sz_arg - len(inputs)))),
            (_P * sz_res)(*([r.ctypes.data_as(_P) for r in outputs] + [_P()] * (sz_res - len(outputs)))),
            self._iw.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong)),
            self._w.ctypes.data_as(_P),
            0,
        )
        self._name = name

    def call(self) -> None:
        if self._c(*self._args) != 0:
            raise RuntimeError(f"compiled {self._name} returned an error")
