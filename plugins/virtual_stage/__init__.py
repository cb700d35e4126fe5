"""The virtual dual light stage: a simulated galvo, camera and laser sharing one ray-traced optical rig.

``plugin.PLUGIN`` is the ``virtual-stage`` instrument plugin; ``truth`` gives the simulator's ground truth
(reflectance functions and direct renders) for tests and ``dualstage truth``. docs/virtual-stage.md.
"""
