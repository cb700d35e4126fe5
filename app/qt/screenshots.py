"""Screenshots of the desktop application's main views, taken while it scans the virtual stage.

    python -m dualstage.app.qt.screenshots --out DIR [--grid 16]

Needs a display (``xvfb-run -a -s "-screen 0 1600x1000x24"`` works). It connects the virtual stage (glossy
sphere), picks a lighting direction on the fisheye monitor, scans a small grid into a temporary dataset,
and saves, half-way through the scan (paused there for the picture) ``main-window.png``, and at the end
``instrument-panel.png``, ``scan-panel.png``, ``fisheye-monitor.png``, ``bounce-light.png`` and
``progress-image.png`` (``--jpeg``: ``.jpg``). The README's picture of the main window is
``docs/images/main-window.jpg``, made with ``--only-main --width 1200 --jpeg``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from PySide6.QtCore import QSettings, Qt
from PySide6.QtWidgets import QWidget

from dualstage.instrument.engine.states import RunState
from dualstage.instrument.scan_plan import plan_from_dict

from .application import application
from .main_window import QtMainWindow


def _wait(condition: Callable[[], bool], timeout: float, what: str) -> None:
    app = application()
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            raise TimeoutError(f"screenshots: gave up waiting for {what} after {timeout:.0f} s")
        app.processEvents()
        time.sleep(0.01)


def _settle(seconds: float) -> None:
    end = time.monotonic() + seconds
    app = application()
    while time.monotonic() < end:
        app.processEvents()
        time.sleep(0.01)


def _save(widget: QWidget, path: Path, width: int | None, jpeg: bool) -> Path:
    image = widget.grab()
    if width is not None and image.width() > width:
        image = image.scaledToWidth(width, Qt.TransformationMode.SmoothTransformation)
    if jpeg:
        path = path.with_suffix(".jpg")
    # The camera's noise does not compress: a PNG of the window is ~400 kB, a JPEG at 85 ~100 kB.
    if not image.save(str(path), "JPG" if jpeg else "PNG", 85 if jpeg else -1):
        raise OSError(f"{path}: could not write the screenshot")
    print(f"screenshots: wrote {path} ({image.width()}x{image.height()})", file=sys.stderr)
    return path


def take(
    out: Path, *, grid: int = 16, only_main: bool = False, width: int | None = None, jpeg: bool = False
) -> list[Path]:
    """Run the scan and save the screenshots into ``out``; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    application()
    written: list[Path] = []
    with tempfile.TemporaryDirectory(prefix="dualstage-screenshots-") as tmp:
        settings = QSettings(str(Path(tmp) / "settings.ini"), QSettings.Format.IniFormat)
        window = QtMainWindow(settings)
        window.resize(1500, 920)
        window.show()
        window.instrument_panel.chooser.set_option("virtual-stage", "scene", "glossy-sphere")
        window.instrument_panel.connect_instrument()
        _wait(
            lambda: window.instrument_panel.connected is not None and window.calibration is not None,
            60,
            "the virtual stage to connect",
        )
        plan = {"rows": grid, "cols": grid, "exposures": [2e-6, 5e-4, 4e-3], "block": [4, 4]}
        window.editor.set_plan(plan_from_dict(plan))
        window.scan_panel.out_edit.setText(str(Path(tmp) / "scan"))
        window.fisheye.direction_picked.emit(120.0, 250.0)
        window.start_scan()
        _wait(lambda: window.session is not None, 60, "the scan to start")
        session = window.session
        assert session is not None
        half = grid * grid * 3 // 2
        _wait(lambda: session.record.frames >= half, 300, "half the scan")
        window.controller.pause()
        _wait(lambda: session.state is RunState.PAUSED, 60, "the pause")
        window.monitors.redraw(final=True)
        _settle(1.5)  # the plots and the fisheye catch up
        written.append(_save(window, out / "main-window.png", width, jpeg))
        if not only_main:
            window.controller.resume()
            _wait(lambda: not window.controller.active, 600, "the scan to finish")
            window.monitors.redraw(final=True)
            window.docks["instrument"].raise_()
            _settle(1.0)
            written.append(_save(window.instrument_panel, out / "instrument-panel.png", width, jpeg))
            window.docks["scan"].raise_()
            _settle(0.5)
            written.append(_save(window.scan_panel, out / "scan-panel.png", width, jpeg))
            written.append(_save(window.fisheye, out / "fisheye-monitor.png", width, jpeg))
            written.append(_save(window.bounce, out / "bounce-light.png", width, jpeg))
            written.append(_save(window.progress_image, out / "progress-image.png", width, jpeg))
        else:
            window.controller.abort()
            _wait(lambda: not window.controller.active, 60, "the scan to stop")
        window.close()
        _settle(0.2)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m dualstage.app.qt.screenshots",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--out", type=Path, required=True, help="folder for the PNG files")
    parser.add_argument("--grid", type=int, default=16, help="scan pixels across and down (default 16)")
    parser.add_argument("--only-main", action="store_true", help="only the main window, half-way")
    parser.add_argument("--width", type=int, help="scale images down to this width (pixels)")
    parser.add_argument("--jpeg", action="store_true", help="JPEG files (quality 85) instead of PNG")
    args = parser.parse_args(argv)
    take(args.out, grid=args.grid, only_main=args.only_main, width=args.width, jpeg=args.jpeg)
    return 0


if __name__ == "__main__":
    sys.exit(main())
