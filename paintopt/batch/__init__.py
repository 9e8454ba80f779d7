"""Many problems, or many settings of one, as independent tasks on an engine.

``paintopt batch`` and ``paintopt sweep``: :mod:`tasks` turns inputs into :class:`~tasks.Task`
records (one problem file plus dotted overrides, an output folder, a content hash);
:mod:`run` solves one task exactly as ``paintopt solve`` does and returns its row; :mod:`engines`
runs tasks serially, on a process pool here (``local``) or on Ray (``ray``); :mod:`summary`
writes ``batch.csv``, ``batch.json`` and ``index.html`` and finds the Pareto front of a sweep.
This is an application layer: stage packages never import it.
"""
