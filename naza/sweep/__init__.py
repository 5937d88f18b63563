"""``naza sweep``: a grid of walking scenarios run in parallel, on this machine or on a Ray cluster.

- :mod:`naza.sweep.spec`: the sweep file, its cases built and validated up front;
- :mod:`naza.sweep.run`: one case as a ``naza walk`` process, the local pool and the Ray pool;
- :mod:`naza.sweep.driver`: the sweep's directory, ``--resume``, progress;
- :mod:`naza.sweep.results`: the table (CSV, JSON), the limits, the plots;
- :mod:`naza.sweep.cli`: the command (docs/sweep.md).
"""
