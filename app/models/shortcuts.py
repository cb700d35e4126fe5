"""The main window's commands: menu text, keyboard shortcut, status tip (docs/operator-guide.md lists them).

Start, pause and abort sit on F5, F6 and Shift+F5, as run, pause and stop do in most tools; abort always
asks first.
"""

from __future__ import annotations

#: key -> (menu text, shortcut or "", status tip)
SHORTCUTS: dict[str, tuple[str, str, str]] = {
    "load_plan": ("&Load plan\u2026", "Ctrl+O", "Read a scan plan (TOML) into the editor"),
    "save_plan": ("&Save plan\u2026", "Ctrl+S", "Write the editor's plan to a TOML file"),
    "load_calibration": ("Load &calibration\u2026", "Ctrl+L", "Use a calibration file for the next scans"),
    "resume_dataset": (
        "&Resume interrupted scan\u2026",
        "Ctrl+Shift+O",
        "Finish a dataset whose journal is incomplete",
    ),
    "relight": (
        "Re&light a dataset…",
        "Ctrl+R",
        "Open a processed dataset in the real-time relighting window",
    ),
    "process_scan": (
        "&Process the finished scan\u2026",
        "Ctrl+P",
        "Turn the scan that just finished into its reflectance field, then relight it",
    ),
    "process": (
        "Process a &dataset\u2026",
        "Ctrl+Shift+P",
        "Turn a complete dataset's raw frames into its reflectance field (continues a stopped processing)",
    ),
    "verify": (
        "&Verify a dataset\u2026",
        "",
        "Check every chunk of a dataset against its checksum; a damaged one can be repaired",
    ),
    "quit": ("&Quit", "Ctrl+Q", "Close the application (asks first while a scan runs)"),
    "calibrate": (
        "&Calibrate\u2026",
        "Ctrl+Shift+K",
        "Measure a new calibration of the connected instrument, step by step",
    ),
    "sphere_object": (
        "&Take the object out / put it back",
        "",
        "The instrument takes the object out of the sphere (a calibration needs it empty) or puts it back",
    ),
    "connect": ("C&onnect / disconnect", "Ctrl+K", "Connect the instrument chosen in the Instrument panel"),
    "start": ("S&tart scan", "F5", "Start the plan into the output directory"),
    "pause": ("&Pause / resume scan", "F6", "Pause after the current point, or resume"),
    "abort": ("&Abort scan\u2026", "Shift+F5", "Stop after the current point; finished blocks are kept"),
    "reset_layout": ("&Reset layout", "", "Put every panel back in its place"),
    "shortcuts": ("&Keyboard shortcuts", "F1", "List the keyboard shortcuts"),
}
