"""The reference-image sub-commands of ``mitsuba-fabric``: references, regression, convergence, stability."""
from __future__ import annotations


def add_subparsers(sub) -> None:
    from . import convergence, generate, regression, stability
    generate.add_subparser(sub)
    regression.add_subparser(sub)
    convergence.add_subparser(sub)
    stability.add_subparser(sub)
