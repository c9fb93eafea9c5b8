"""Exception hierarchy shared by all agridem modules.

Every error agridem raises on purpose derives from :class:`AgridemError`, so callers (the CLI,
notebooks, calibration drivers) can catch "anything agridem complained about" with one clause
without also swallowing genuine programming errors.  The concrete classes additionally derive
from the matching built-in exception, so code written against plain Python conventions
(``except ValueError``) keeps working.
"""
from __future__ import annotations

__all__ = ["AgridemError", "ConfigError", "SimulationError"]


class AgridemError(Exception):
    """Base class of all errors raised deliberately by agridem."""


class ConfigError(AgridemError, ValueError):
    """An input (material, preset name, option, configuration file) is invalid.

    Messages name the offending field, the value given and the accepted range or choices, so
    that the user can fix the input without reading the source.
    """


class SimulationError(AgridemError, RuntimeError):
    """A simulation reached a state it cannot continue from (instability, lost particles, ...)."""
