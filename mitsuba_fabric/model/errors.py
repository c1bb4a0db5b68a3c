"""The exception type for invalid user input, and the warning category of the package."""
from __future__ import annotations


class FabricError(ValueError):
    """Invalid user input (scene parameter, mask or weave file). The message names the parameter."""


class FabricWarning(UserWarning):
    """Something the user should change, where the result is still defined (the message says what)."""
