"""``sphbench watch``: a local web dashboard of a run, live while it is recorded.

Starlette serves one page, plotly.js from the plotly package (nothing is fetched from the
internet) and two JSON endpoints: ``/api/live``, the plotted series, refreshed from only
what the run file gained (:mod:`.live`), and ``/api/summary``, the ``analyze --json`` object
as of the last flush. docs/dashboard.md says why these libraries.
"""
