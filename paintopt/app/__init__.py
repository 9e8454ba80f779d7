"""The application layer: what the command line runs on top of the stages.

The stage packages (``scan``, ``coverage``, ``robot``, ``collision``, ``ik``, ``timing``,
``validate``, ``paint``, ``export``) and :mod:`paintopt.pipeline` compute and write their own
records; they never import :mod:`paintopt.viz`, :mod:`paintopt.bench` or this package
(``tests/test_layers.py`` checks it). Here the results are drawn and the commands' folders
written: :mod:`~paintopt.app.solve` (the ``paintopt solve`` folder with plots and playback),
:mod:`~paintopt.app.path` (``paintopt path``), :mod:`~paintopt.app.workspace`
(``paintopt workspace``), :mod:`~paintopt.app.compare_ik` (the IK comparison harness) and
:mod:`~paintopt.app.readme` (the README performance section). :mod:`paintopt.bench` sits above
this package; nothing here imports it.

Modules are imported where used (nothing is imported here), so the command line stays fast to start.
"""
