"""The ``hoikit`` command tree (wiring only)."""
