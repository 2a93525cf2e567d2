"""Exception classes of :mod:`agents`.

Every error the package raises on its own derives from :class:`AgentError` and from the builtin
class a user would catch for it (``ValueError`` for bad values, ``ImportError`` for a missing
extra), so both ``except agents.errors.AgentError`` and ``except ValueError`` work. The
``safe-exo`` console script prints these (and :class:`shields.errors.ShieldError`) as one line,
``safe-exo: error: <message>``, without a traceback.
"""

from __future__ import annotations

from collections.abc import Iterable


class AgentError(Exception):
    """Base class of every error raised by :mod:`agents`."""


class AgentInputError(AgentError, ValueError):
    """Bad input to the training / comparison tooling (metrics, configs, command options)."""


class CompareError(AgentError, RuntimeError):
    """Some runs of a comparison failed; the finished ones are saved and will be skipped."""


class MissingExtraError(AgentError, ImportError):
    """An optional dependency (an extra of the package) is not installed."""


class ClairvoyantError(AgentError, RuntimeError):
    """The clairvoyant programme failed, or its solution replayed differently in the env."""


def check_exact_keys(owner: str, given: Iterable[str], expected: Iterable[str]) -> None:
    """Refuse a settings mapping whose keys are not exactly ``expected``.

    :param owner: what the settings belong to, for the message (e.g. a YAML entry's name).
    :param given: the keys given.
    :param expected: the keys the settings have.
    :raises AgentInputError: naming the unknown and the missing keys and the expected ones.
    """
    given, expected = set(given), set(expected)
    unknown, missing = sorted(given - expected), sorted(expected - given)
    if unknown or missing:
        raise AgentInputError(
            f"{owner}: unknown keys {unknown}, missing keys {missing}; expected {sorted(expected)}"
        )
