"""Exception classes of :mod:`safe_exo_env`.

Every error derives from :class:`SafeExoError` and from ``ValueError`` (they all report a bad
value handed to the env), so ``except ValueError`` keeps working for generic callers.
"""

from __future__ import annotations


class SafeExoError(Exception):
    """Base class of every error raised by :mod:`safe_exo_env`."""


class EnvConfigError(SafeExoError, ValueError):
    """A constructor argument (plant, period, reference, observation layout) is invalid."""


class InvalidActionError(SafeExoError, ValueError):
    """An action is non-finite or has the wrong shape; it never reaches the state."""


class InvalidResetOptionError(SafeExoError, ValueError):
    """``reset(options=...)`` carries an unknown key or an invalid ``kh`` / ``state``."""
