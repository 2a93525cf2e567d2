"""Exception classes of :mod:`shields`.

Every error the package raises on bad input derives from :class:`ShieldError` and from the
builtin class a user would catch for it (``ValueError`` for bad values), so both
``except shields.ShieldError`` and ``except ValueError`` work.
"""

from __future__ import annotations


class ShieldError(Exception):
    """Base class of every error raised by :mod:`shields`."""


class PlantSpecError(ShieldError, ValueError):
    """An uncertain plant or safety specification is malformed (non-finite, wrong length, ...)."""


class InfeasibleSynthesisError(ShieldError, RuntimeError):
    """The LMIs (30)-(34) have no solution; the message says which condition blocks them."""


class CertificateError(ShieldError, ValueError):
    """A certificate fails validation: bad shapes, not positive definite, or an LMI fails."""


class CertificateFileError(CertificateError):
    """A certificate file is missing, corrupt, truncated or of an unknown schema version."""


class CertificateMismatchError(CertificateError):
    """A certificate does not certify the plant / period / input bound it is used with."""


class SampledDataError(ShieldError, ValueError):
    """No sound sampled-data margin exists for the requested control period."""


class ShieldConfigError(ShieldError, ValueError):
    """A shield or estimator was configured with inconsistent or out-of-range options."""


class InvalidStateError(ShieldError, ValueError):
    """A state (or batch of states) given to a norm has the wrong shape or is not finite."""


class InconsistentDataError(ShieldError, RuntimeError):
    """The measured outputs contradict the model the shield certifies (``on_inconsistency=
    "raise"``): the message names the check that failed and its values."""


class ShieldAssumptionWarning(UserWarning):
    """The shield cannot check an assumption (an env it cannot see into): the message says
    what it then trusts."""


class InconsistentDataWarning(UserWarning):
    """The measured outputs contradict the model (``on_inconsistency="warn"``; once per
    episode and env)."""
