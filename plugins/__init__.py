"""Implementations of the instrument interfaces: the virtual stage and real drivers, found through entry points."""
