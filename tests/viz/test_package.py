"""paintopt.viz: the lazily imported names it exports."""

from __future__ import annotations

import paintopt.viz as viz


def test_all_lists_every_lazy_name_and_each_resolves():
    assert viz.__all__ == sorted(viz._LAZY)
    for name in viz.__all__:
        assert callable(getattr(viz, name))
