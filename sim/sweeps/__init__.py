"""The shipped sweeps (``naza sweep --list``): TOML files read by :mod:`naza.sweep.spec`."""
