"""The multi-scale Z-test lives in :mod:`mitsuba_fabric.oracle.multiscale` (one implementation
for ``compare`` and ``regression``); this module re-exports it for the reference tools."""
from __future__ import annotations

from ...oracle.multiscale import (DEFAULT_SCALES, VARIANCE_MODES, binomial_interval,  # noqa: F401
                                  candidate_variance, model_ztest, multiscale_ztest, pool, summary_line)
