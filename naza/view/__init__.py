"""The 3D view of the robot in a web browser: live (``naza walk --view``) and replayed (``naza view RUN_DIR``).

- :mod:`naza.view.scene`: what is drawn (geometry from ``robot`` and ``legs``, frames from records);
- :mod:`naza.view.runs`: a recorded run directory read back for the replay (:func:`naza.view.runs.load_run`,
  on :func:`naza.record.load_run`);
- :mod:`naza.view.server`: the HTTP server (standard library) with the page and its vendored three.js;
- :mod:`naza.view.live`: the tick callback that publishes a running simulation's frames;
- :mod:`naza.view.browser`: headless Chromium driven over the DevTools protocol (screenshots, tests).

It imports ``robot`` and ``legs`` only (the replay's :func:`naza.view.runs.load_run` imports
:mod:`naza.record`, the run directory's reader, when it loads a run): the callers (``naza.cli``)
give it the scenario's robot and terrain.
"""
