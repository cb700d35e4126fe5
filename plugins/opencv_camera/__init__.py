"""A ``Camera`` over OpenCV's ``VideoCapture``: a camera by index, a network stream, or a recorded video file.

The plugin (``plugin.py``, entry point ``opencv-camera``) builds an ``OpenCVCamera`` (``driver.py``).
A video file plays back as a camera, which lets a scan or a monitor be tried on recorded footage.
"""

from .capture import SourceKind
from .driver import OpenCVCamera

__all__ = ["OpenCVCamera", "SourceKind"]
