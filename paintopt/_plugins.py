"""Classes named ``"module.path:ClassName"`` in a problem file (IK solvers, tool-path modifiers):
one loader, so both registries refuse the same mistakes with the same words."""

from __future__ import annotations

import importlib


def is_target(name: str) -> bool:
    """``name`` has the ``module.path:ClassName`` form (both parts non-empty)."""
    module, sep, cls = name.partition(":")
    return bool(sep and module and cls)


def load_class(target: str, base: type, *, what: str, error: type[Exception], article: str = "a") -> type:
    """The class ``target`` (``"module.path:ClassName"``) names, checked to subclass ``base``.

    Raises:
        error: ``"{what} is not available: ..."`` when the module or class cannot be imported (the
            user's code may fail in any way), ``"{what} is not {article} Base subclass (module.Base)"``.
    """
    module, _, cls = target.partition(":")
    try:
        klass = getattr(importlib.import_module(module), cls)
    except Exception as exc:  # not importable, no such class, or the module itself fails: the user's code
        raise error(f"{what} is not available: {type(exc).__name__}: {exc}") from exc
    if not (isinstance(klass, type) and issubclass(klass, base)):
        raise error(f"{what} is not {article} {base.__name__} subclass ({base.__module__}.{base.__name__})")
    return klass
