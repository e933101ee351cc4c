"""The ``--profile`` option as the hardware tests read it (a plain module, importable by name)."""

from __future__ import annotations


def profile_option(config) -> str | None:
    """The value of ``--profile``, or None when not given (or not registered in this run)."""
    try:
        return config.getoption("--profile")
    except ValueError:
        return None
