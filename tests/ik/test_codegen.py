"""Compiled CasADi functions: results against CasADi's own evaluation, and the keyed disk cache."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from paintopt.ik import codegen
from paintopt.ik.codegen import FastFunction, find_compiler

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")


def _function(scale: float) -> ca.Function:
    x = ca.SX.sym("x", 3)
    y = ca.SX.sym("y", 2, 2)
    return ca.Function("paintopt_test_fn", [x, y], [ca.sin(x) * scale, y @ y.T + ca.sumsqr(x)])


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("PAINTOPT_CACHE", str(tmp_path))
    return tmp_path / "ik"


def _check(fast: FastFunction, fn: ca.Function, rng) -> None:
    x, y = rng.normal(size=3), rng.normal(size=(2, 2))
    want = [np.array(o) for o in fn(x, y)]
    got = fast(x, y)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-13, atol=1e-13)


@needs_cc
def test_cached_loads_without_building(cache):
    rng = np.random.default_rng(0)
    fn = _function(2.0)
    first = FastFunction.cached("k1", lambda: fn, name="paintopt_test_fn")
    assert first.compiled and list(cache.glob("paintopt_test_fn_*.json"))
    _check(first, fn, rng)

    def must_not_build():
        raise AssertionError("built although cached")

    again = FastFunction.cached("k1", must_not_build, name="paintopt_test_fn")
    assert again.compiled and again.library == first.library
    _check(again, fn, rng)
    # bound calls work on the cache-loaded function too
    x, y = np.zeros(3), np.zeros(4)
    outs = [np.zeros(3), np.zeros(4)]
    bound = again.bind([x, y], outs)
    x[:] = [0.1, 0.2, 0.3]
    y[:] = [1.0, 2.0, 3.0, 4.0]
    bound.call()
    np.testing.assert_allclose(outs[0], 2.0 * np.sin(x), rtol=1e-13)


@needs_cc
def test_other_key_builds_its_own(cache):
    rng = np.random.default_rng(1)
    a = FastFunction.cached("ka", lambda: _function(1.0), name="paintopt_test_fn")
    b = FastFunction.cached("kb", lambda: _function(3.0), name="paintopt_test_fn")
    assert a.library != b.library
    _check(b, _function(3.0), rng)


def test_without_jit_uses_the_vm(cache):
    fn = _function(2.0)
    fast = FastFunction.cached("k", lambda: fn, name="paintopt_test_fn", jit=False)
    assert not fast.compiled and not list(cache.glob("*.json"))
    _check(fast, fn, np.random.default_rng(2))


@needs_cc
def test_stale_entry_is_rebuilt(cache):
    fn = _function(2.0)
    first = FastFunction.cached("k", lambda: fn, name="paintopt_test_fn")
    first.library.unlink()  # the library went missing: the entry must not be trusted
    again = FastFunction.cached("k", lambda: fn, name="paintopt_test_fn")
    assert again.compiled and again.library.is_file()
    _check(again, fn, np.random.default_rng(3))
    assert codegen.cache_dir() == cache
