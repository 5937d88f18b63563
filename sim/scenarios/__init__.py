"""The walking scenarios shipped with the project (TOML files; see sim/scenario.py)."""
