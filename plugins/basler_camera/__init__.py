"""The ``basler-camera`` plugin: a Basler camera through pypylon, Basler's binding of its pylon SDK.

pypylon is an optional dependency (``pip install 'dualstage[basler]'``); without it this package does not
import, and ``dualstage plugins`` lists the plugin as failed with the reason below.
"""

import warnings

with warnings.catch_warnings():
    # pypylon's SWIG modules warn as they load ("builtin type SwigPyPacked has no __module__ attribute"),
    # and with warnings turned into errors (pytest's filterwarnings, python -W error) that warning crashes
    # the interpreter inside the extension's initialisation: it is silenced for this import alone.
    warnings.filterwarnings(
        "ignore", r"builtin type (SwigPy\w+|swigvarlink) has no __module__", DeprecationWarning
    )
    try:
        from pypylon import genicam, pylon  # noqa: F401  (loaded here, under the filter)
    except ImportError as exc:
        raise ImportError(
            "pypylon (Basler's pylon SDK for Python) is not installed: pip install 'dualstage[basler]'"
        ) from exc

from .driver import BaslerCamera  # after pypylon, loaded above

__all__ = ["BaslerCamera"]
