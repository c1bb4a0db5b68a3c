"""Sub-commands for the references: references, regression (+ the oracle's validation report),
convergence, stability."""
from __future__ import annotations


def add_subparsers(sub) -> None:
    from . import convergence, generate, oracle_validation, regression, stability
    generate.add_subparser(sub)
    oracle_validation.add_options(regression.add_subparser(sub))
    convergence.add_subparser(sub)
    stability.add_subparser(sub)
