"""A stored result's identity, besides its settings: an explicit results version and the
versions of the libraries that computed it.

Every stored result (a run's JSON, a resumable checkpoint, a results folder's
``settings.json``, a benchmark's kept run) is keyed by its settings and this identity, through
:meth:`agents.training.config.RunConfig.config_hash` or recorded beside the settings, and is reused
only
while both are unchanged. The source files are not part of it: an edit that changes no figure
keeps every stored result, and one that does change a figure says so by bumping
:data:`RESULTS_VERSION`.
"""

from __future__ import annotations

import importlib.metadata
from typing import Any

from agents.errors import AgentInputError

#: The version of what a run computes, part of every result's identity (:func:`result_identity`).
#: Bump it in the commit that changes a run's figures at equal settings and library versions
#: (the env, the shield, training, evaluation, or a shipped certificate), so that results
#: stored before are refused, not reused; an edit that changes no figure (a comment, a
#: refactor, a speed-up) leaves it alone.
RESULTS_VERSION = 1
#: The distributions whose versions are part of a result's identity: this package and the
#: libraries that compute a run's figures.
IDENTITY_DISTRIBUTIONS = (
    "safe-exo",
    "numpy",
    "scipy",
    "cvxpy",
    "gymnasium",
    "torch",
    "stable-baselines3",
)


def result_identity() -> dict[str, Any]:
    """What, besides its settings, a stored result was made with: :data:`RESULTS_VERSION` and
    the versions of :data:`IDENTITY_DISTRIBUTIONS`.

    :return: ``{"results_version": int, "versions": {distribution: version}}``.
    :raises AgentInputError: if one of the distributions is not installed (safe-exo itself
        included: ``pip install -e .``).
    """
    versions = {}
    for name in IDENTITY_DISTRIBUTIONS:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            raise AgentInputError(
                f"the distribution {name!r} is not installed; a result's identity records its "
                "version (install the project with `pip install -e .`)"
            ) from None
    return {"results_version": RESULTS_VERSION, "versions": versions}
