"""The desktop application's Qt views (PySide6 + pyqtgraph): the main window, panels, monitors, wizard.

Each view takes its model from ``dualstage.app.models`` and shows it; only this package imports Qt.
"""
