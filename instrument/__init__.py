"""Device interfaces, limits and errors, the plugin registry, scan plans and the dataset store; no Qt.

Imports ``dualstage.processing`` only; plugins implement the interfaces defined here.
"""
