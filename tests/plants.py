"""Plant files (the TOML of :mod:`shields.problem`) that more than one test reads."""

from __future__ import annotations


def paper_toml(name: str = "exo") -> str:
    """The paper's exoskeleton by its two vertices (``kh`` = 4 and 12), with the paper's backup,
    limits and synthesis settings: the same problem as the ``paper`` preset.

    :param name: the plant's name in the file.
    """
    return f"""
name = "{name}"
[plant]
vertices = [{{ a = [12.0, 4.0], b = [0.0, 4.0] }}, {{ a = [12.0, 12.0], b = [0.0, 12.0] }}]
[backup]
k = -1.2
[constraints]
u_max = 1.2
F = [[-1.0, 0.08333333333333333]]
[synthesis]
directions = [[1.0, 0.0], [1.0, 12.0]]
alpha0 = 0.5
"""
