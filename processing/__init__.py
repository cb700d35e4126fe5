"""Pure numerical code of dualstage: fisheye geometry, environment maps, HDR merge, bounce light, relighting.

Nothing here imports Qt or any other part of dualstage; every function takes and returns numpy arrays
(or plain dataclasses) and states its units and array shapes. Conventions are in ``docs/conventions.md``.
"""
