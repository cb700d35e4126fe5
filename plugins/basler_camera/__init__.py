"""The ``basler-camera`` plugin: a Basler camera through pypylon, Basler's binding of its pylon SDK.

pypylon is an optional dependency (``pip install 'dualstage[basler]'``); without it this package does not
import, and ``dualstage plugins`` lists the plugin as failed with the reason below.
"""

try:
    import pypylon  # noqa: F401  (only to say clearly what is missing)
except ImportError as exc:
    raise ImportError(
        "pypylon (Basler's pylon SDK for Python) is not installed: pip install 'dualstage[basler]'"
    ) from exc

from .driver import BaslerCamera

__all__ = ["BaslerCamera"]
