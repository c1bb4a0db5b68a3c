import os
from pathlib import Path

import pytest

import mitsuba_fabric  # noqa: F401  (keeps the LLVM selection explicit; the start-up hook does it too)

# The external Virtual Loom example data lies beside the checkout (../shared/data), read-only; some
# checkouts carry it inside instead (shared/data). CI has it: there a test marked ``virtual_loom``
# fails instead of skipping when it is absent (and .ci/run also fails on such a skip).
_CANDIDATES = [Path(__file__).resolve().parents[k] / "shared" / "data" for k in (2, 1)]
SHARED = next((c for c in _CANDIDATES if c.is_dir()), _CANDIDATES[0])
VIRTUAL_LOOM_ESPOLIN = SHARED / "virtual-loom-espolin"
VIRTUAL_LOOM_ABSENT = (f"Virtual Loom example data absent: expected at {VIRTUAL_LOOM_ESPOLIN} "
                       "(../shared/data beside the checkout; present in CI)")


def pytest_runtest_setup(item):
    if item.get_closest_marker("virtual_loom") and not VIRTUAL_LOOM_ESPOLIN.is_dir():
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(VIRTUAL_LOOM_ABSENT + " -- CI must have it", pytrace=False)
        pytest.skip(VIRTUAL_LOOM_ABSENT)


@pytest.fixture(scope="module")
def mi():
    """Mitsuba in the llvm_ad_rgb variant with every mitsuba-fabric plugin registered."""
    return mitsuba_fabric.set_variant("llvm_ad_rgb")
