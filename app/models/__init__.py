"""The application's Qt-free models: sessions, the scan record, the calibration wizard's model, settings.

Nothing here imports Qt (an import-linter contract keeps it so): the views in ``dualstage.app.qt`` take a
model and show it.
"""
