"""The desktop application (PySide6 + pyqtgraph): instrument control, scans, live monitors."""
