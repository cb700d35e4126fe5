"""Data files (shaders, default configurations, icons), loaded with ``importlib.resources``."""
