"""Implementations of the instrument interfaces (virtual stage, real drivers), found through entry points."""
