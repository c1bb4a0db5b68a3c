"""The one exception type for invalid user input."""
from __future__ import annotations


class FabricError(ValueError):
    """Invalid user input (scene parameter, mask or weave file). The message names the parameter."""
