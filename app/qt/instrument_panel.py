"""The instrument panel: choose plugins, connect, see each device's state, and set exposure, gain, laser
and galvo position by hand. Every device call goes through the device queue (never the GUI thread).

While a scan runs the panel is locked (``set_locked``): the scan owns the devices.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from PySide6.QtCore import QTimer, Signal
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QDoubleSpinBox,
    QFormLayout,
    QGridLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QPushButton,
    QVBoxLayout,
    QWidget,
)

from dualstage.instrument.devices import Frame
from dualstage.instrument.instrument import Instrument
from dualstage.instrument.limits import COMMAND_MAX, COMMAND_MIN
from dualstage.instrument.sphere_contents import SphereContents, contents_text, object_out
from dualstage.instrument.units import format_watts

from ..models.device_session import ConnectedInstrument, DeviceSession, DeviceState, InstrumentChoice
from ..models.latest_value import LatestValue
from .messages import show_error
from .plugin_chooser import QtPluginChooser
from .steady_label import steady_label
from .tasks import QtTaskQueue
from .unit_boxes import INVALID_STYLE, QtCommandBox, QtSecondsBox

log = logging.getLogger(__name__)

STATE_COLOURS = {
    DeviceState.DISCONNECTED: "#8a8a8a",
    DeviceState.CONNECTING: "#d89a00",
    DeviceState.CONNECTED: "#1e9e3a",
    DeviceState.SCANNING: "#1565c0",
    DeviceState.FAILED: "#c62828",
}
LIVE_INTERVAL_MS = 60  # about 15 live frames a second: enough to aim, little load on a real camera


class QtDeviceIndicator(QLabel):
    """A coloured dot and the device's state."""

    def __init__(self, name: str) -> None:
        super().__init__()
        self.name = name
        self.state = DeviceState.DISCONNECTED
        self.set_state(DeviceState.DISCONNECTED)

    def set_state(self, state: DeviceState) -> None:
        self.state = state
        self.setText(f"<span style='color:{STATE_COLOURS[state]}'>&#9679;</span> {self.name}: {state.value}")


class QtInstrumentPanel(QWidget):
    """See the module docstring. ``instrument_changed`` carries the ``ConnectedInstrument`` or None."""

    instrument_changed = Signal(object)
    states_changed = Signal(str)  # state_summary()
    contents_changed = Signal()  # the object was taken out of the sphere or put back

    def __init__(self, session: DeviceSession, tasks: QtTaskQueue, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.session, self.tasks = session, tasks
        self.connected: ConnectedInstrument | None = None
        self.live_frames = LatestValue[Frame]()
        self._locked = False
        self._live_pending = False
        # device commands submitted so far: a status read before the latest of them is stale for the controls
        self._commands = 0

        self.chooser = QtPluginChooser(session.registry)
        self.connect_button = QPushButton("Connect")
        self.connect_button.setToolTip("Build the instrument from the chosen plugins and connect it")
        self.connect_button.clicked.connect(self.toggle_connection)
        self.indicators = {name: QtDeviceIndicator(name) for name in ("galvo", "camera", "laser")}

        self.exposure = QtSecondsBox(1e-7, 60.0, 4e-3)
        self.exposure.setToolTip(
            "Camera exposure for the live view (a scan uses its plan's exposures): 200u, 0.5 ms, 4m, 1 s; "
            "the arrows double and halve it"
        )
        self.gain = QDoubleSpinBox(decimals=2, minimum=1.0, maximum=64.0)
        self.laser_mw = QDoubleSpinBox(decimals=3, minimum=0.0, maximum=1000.0, suffix=" mW")
        self.laser_mw.setValue(1.0)
        self.laser_on = QCheckBox("laser on")
        self.interlock_label = steady_label("interlock: ? (read when the laser is switched)")
        self.galvo_x = QtCommandBox("x", COMMAND_MIN, COMMAND_MAX)
        self.galvo_y = QtCommandBox("y", COMMAND_MIN, COMMAND_MAX)
        for box in (self.galvo_x, self.galvo_y):
            box.setToolTip(
                f"Galvo {box.axis} target in command units ({COMMAND_MIN} to {COMMAND_MAX}, or the galvo's "
                "soft limits once connected; the plan's region uses the same units); Go moves there"
            )
            box.problem_changed.connect(self._show_position_problem)
        self.position_problem = steady_label("")
        self.position_problem.setObjectName("galvo-position-problem")
        self.position_problem.setStyleSheet(INVALID_STYLE)
        self.jog_step = QComboBox()
        self.jog_step.addItems(["10", "100", "1000", "4000"])
        self.jog_step.setCurrentIndex(2)
        self.readback_label = steady_label("position: -")
        self.sphere_label = steady_label("")
        self.sphere_button = QPushButton("Take the object out")
        self.sphere_button.setObjectName("sphere-object-button")
        self.sphere_button.setToolTip(
            "The instrument takes the object out of the sphere (a calibration needs it empty) or puts it back"
        )
        self.sphere_button.clicked.connect(self.move_object)
        self._moving_object = False
        self.live_box = QCheckBox("live view")
        self.live_box.setToolTip("Grab frames continuously into the fisheye monitor")

        self.exposure.editingFinished.connect(self._apply_exposure)
        self.gain.editingFinished.connect(self._apply_gain)
        self.laser_mw.editingFinished.connect(self._apply_laser)
        self.laser_on.toggled.connect(self._apply_laser)
        self.live_box.toggled.connect(self._live_toggled)

        self.devices_box = QGroupBox("Devices")
        form = QFormLayout(self.devices_box)
        form.addRow("exposure", self.exposure)
        form.addRow("gain", self.gain)
        laser_row = QHBoxLayout()
        laser_row.addWidget(self.laser_mw)
        laser_row.addWidget(self.laser_on)
        form.addRow("laser", laser_row)
        form.addRow("", self.interlock_label)
        form.addRow("galvo x", self.galvo_x)
        form.addRow("galvo y", self.galvo_y)
        form.addRow("", self.position_problem)
        form.addRow("jog step", self._jog_pad())
        form.addRow("", self.readback_label)
        self.sphere_row = QWidget()
        sphere = QHBoxLayout(self.sphere_row)
        sphere.setContentsMargins(0, 0, 0, 0)
        sphere.addWidget(self.sphere_button)
        sphere.addWidget(self.sphere_label, 1)
        form.addRow("sphere", self.sphere_row)
        form.addRow(self.live_box)

        plugins_box = QGroupBox("Instrument")
        plugins_layout = QVBoxLayout(plugins_box)
        plugins_layout.addWidget(self.chooser)
        row = QHBoxLayout()
        row.addWidget(self.connect_button)
        row.addStretch()
        plugins_layout.addLayout(row)
        for indicator in self.indicators.values():
            plugins_layout.addWidget(indicator)
        layout = QVBoxLayout(self)
        layout.addWidget(plugins_box)
        layout.addWidget(self.devices_box)
        layout.addStretch()
        self._update_enabled()

    def _jog_pad(self) -> QWidget:
        pad = QWidget()
        grid = QGridLayout(pad)
        grid.setContentsMargins(0, 0, 0, 0)
        grid.addWidget(self.jog_step, 1, 3)
        self.jog_buttons: dict[str, QPushButton] = {}
        for text, (r, c), (dx, dy) in (
            ("\u2191", (0, 1), (0, 1)),
            ("\u2190", (1, 0), (-1, 0)),
            ("\u2192", (1, 2), (1, 0)),
            ("\u2193", (2, 1), (0, -1)),
        ):
            button = QPushButton(text)
            button.setFixedWidth(32)
            button.clicked.connect(lambda _=False, dx=dx, dy=dy: self.jog(dx, dy))
            grid.addWidget(button, r, c)
            self.jog_buttons[text] = button
        self.go_button = QPushButton("Go")
        self.go_button.setToolTip("Move the galvo to (x, y) in command units")
        self.go_button.clicked.connect(self._apply_position)
        grid.addWidget(self.go_button, 1, 1)
        return pad

    # --- connection -------------------------------------------------------------------------------
    def choice(self) -> InstrumentChoice:
        return self.chooser.choice()

    def set_choice(self, choice: InstrumentChoice) -> None:
        """Show ``choice`` in the plugin chooser (a remembered one)."""
        self.chooser.set_choice(choice)

    def stop_live_view(self) -> None:
        """Turn the live view off (the calibration wizard owns the camera)."""
        self.live_box.setChecked(False)

    def take_live_frame(self) -> Frame | None:
        """The newest live frame not yet shown, or None."""
        return self.live_frames.take()

    def toggle_connection(self) -> None:
        """Connect the chosen plugins, or disconnect (Scan > Connect)."""
        if self.connected is not None:
            self.disconnect_instrument()
        else:
            self.connect_instrument()

    def connect_instrument(self, choice: InstrumentChoice | None = None) -> None:
        """Build and connect the chosen instrument in the device thread; with options the plugins do not
        allow (the chooser marks them), say so and connect nothing."""
        if choice is None:
            problems = self.chooser.problems()
            if problems:
                show_error(
                    self,
                    "The plugin options are not valid: nothing was connected",
                    "\n".join(problems),
                    "Correct the options marked red in the Instrument panel, then Connect again.",
                )
                return
        choice = choice or self.chooser.choice()
        self._set_states(DeviceState.CONNECTING)
        self.connect_button.setEnabled(False)
        log.info("connecting %s", choice.describe())
        self.tasks.submit(lambda: self.session.connect(choice), self.show_connected, self._connect_failed)

    def adopt(self, choice: InstrumentChoice, instrument: Instrument) -> None:
        """Connect an instrument built elsewhere (a resumed scan's, from its dataset) in the device thread."""
        self.chooser.set_choice(choice)
        self._set_states(DeviceState.CONNECTING)
        work = lambda: self.session.adopt(choice, instrument)  # noqa: E731
        self.tasks.submit(work, self.show_connected, self._connect_failed)

    def show_connected(self, connected: ConnectedInstrument) -> None:
        """Show ``connected`` (connected in the device thread) as the panel's instrument."""
        self.connected = connected
        self._set_states(DeviceState.CONNECTED)
        limits = connected.instrument.camera.limits
        self.exposure.setRange(limits.exposure_min, limits.exposure_max)
        galvo = connected.instrument.galvo.limits
        self.galvo_x.set_allowed(galvo.x_min, galvo.x_max)
        self.galvo_y.set_allowed(galvo.y_min, galvo.y_max)
        self.gain.setRange(limits.gain_min, limits.gain_max)
        self.laser_mw.setMaximum(connected.instrument.laser.limits.max_power * 1e3)
        log.info(
            "connected %s (camera %dx%d, %d bit)",
            connected.choice.describe(),
            connected.shape[1],
            connected.shape[0],
            connected.bit_depth,
        )
        self._update_enabled()
        self.show_contents()
        self.refresh_status()
        self.instrument_changed.emit(connected)
        if self.live_box.isChecked():
            self._request_live_frame()

    # --- the object in the sphere ----------------------------------------------------------------
    def contents(self) -> SphereContents | None:
        """The connected instrument's object holder (None: none, or the operator moves the object)."""
        return self.connected.instrument.contents if self.connected is not None else None

    def show_contents(self) -> None:
        """The sphere row: what the sphere holds and the button that moves it (shown only for an
        instrument that can move its object)."""
        contents = self.contents()
        can = contents is not None and contents.has_object
        self.sphere_row.setVisible(can)
        if contents is None or not can:
            return
        self.sphere_button.setText("Put the object back" if object_out(contents) else "Take the object out")
        self.sphere_button.setEnabled(not self._moving_object and not self._locked)
        self.sphere_label.setText(
            "moving the object\u2026" if self._moving_object else contents_text(contents)
        )
        self.sphere_label.setToolTip(contents_text(contents))  # the row may be too short for it

    def move_object(self) -> None:
        """Take the object out of the sphere or put it back, in the device thread."""
        contents = self.contents()
        if contents is None or self._moving_object or self._locked:
            return
        out = not object_out(contents)
        self._moving_object = True
        self.show_contents()

        def moved(_: object) -> None:
            self._moving_object = False
            log.info("%s", contents_text(contents))
            self.show_contents()
            self.contents_changed.emit()

        def failed(exc: BaseException) -> None:
            self._moving_object = False
            self.show_contents()
            self.contents_changed.emit()
            show_error(self, "The object was not moved", exc)

        self.tasks.submit(contents.take_out if out else contents.put_back, moved, failed)

    def _connect_failed(self, exc: BaseException) -> None:
        self._set_states(DeviceState.FAILED)
        self._update_enabled()
        show_error(self, "Connecting the instrument failed", exc)
        self.instrument_changed.emit(None)

    def disconnect_instrument(self) -> None:
        self.live_box.setChecked(False)
        self.tasks.submit(self.session.disconnect, lambda _: self._disconnected(), self._device_failed)

    def _disconnected(self) -> None:
        self.connected = None
        self.laser_on.blockSignals(True)
        self.laser_on.setChecked(False)  # closing the instrument switched it off
        self.laser_on.blockSignals(False)
        self.interlock_label.setText("interlock: ?")
        self.readback_label.setText("position: -")
        self._set_states(DeviceState.DISCONNECTED)
        self._update_enabled()
        self.instrument_changed.emit(None)
        log.info("disconnected")

    def _set_states(self, state: DeviceState) -> None:
        for indicator in self.indicators.values():
            indicator.set_state(state)
        self.states_changed.emit(self.state_summary())

    def state_summary(self) -> str:
        """One line for the status bar: each device and its state."""
        return "  ".join(f"{name} {i.state.value}" for name, i in self.indicators.items())

    def set_locked(self, locked: bool) -> None:
        """Lock the panel while a scan owns the devices (indicators say so)."""
        self._locked = locked
        if locked:
            self.live_box.setChecked(False)
        if self.connected is not None:
            self._set_states(DeviceState.SCANNING if locked else DeviceState.CONNECTED)
        self._update_enabled()
        if not locked and self.connected is not None:
            self.refresh_status()

    def _update_enabled(self) -> None:
        connected = self.connected is not None
        self.chooser.setEnabled(not connected and not self._locked)
        self.connect_button.setEnabled(not self._locked)
        self.connect_button.setText("Disconnect" if connected else "Connect")
        self.devices_box.setEnabled(connected and not self._locked)
        self.show_contents()

    # --- device settings --------------------------------------------------------------------------
    def refresh_status(self) -> None:
        issued = self._commands
        self.tasks.submit(
            self.session.device_status, lambda status: self._show_status(status, issued), self._device_failed
        )

    def _command(
        self,
        work: Callable[[], Any],
        done: Callable[[Any], None] | None,
        failed: Callable[[BaseException], None],
    ) -> None:
        """Submit a device command; a status read requested before it will not overwrite the controls."""
        self._commands += 1
        self.tasks.submit(work, done, failed)

    def _show_status(self, status: dict[str, Any], issued: int) -> None:
        self.show_contents()  # read after the calibration wizard's restore, which may put the object back
        self.contents_changed.emit()
        if issued != self._commands:
            # the operator sent a command after this status was asked for (say, Go right after connecting):
            # the controls hold the new targets, which this status predates
            log.debug("device status predates %d command(s): not shown", self._commands - issued)
            return
        shown = (
            (self.exposure, status["exposure"]),
            (self.gain, status["gain"]),
            (self.laser_mw, status["laser_power"] * 1e3),
        )
        for widget, value in shown:
            widget.blockSignals(True)
            widget.setValue(float(value))
            widget.blockSignals(False)
        self.laser_on.blockSignals(True)
        self.laser_on.setChecked(bool(status["laser_enabled"]))
        self.laser_on.blockSignals(False)
        x, y = status["position"]
        for box, value in ((self.galvo_x, x), (self.galvo_y, y)):  # the targets start where the galvo is
            box.blockSignals(True)
            box.setValue(int(value))
            box.blockSignals(False)
            box.check()
        self.readback_label.setText(f"position: ({x}, {y}) read back")

    def _show_position(self, position: tuple[int, int]) -> None:
        """The galvo's read-back; the x and y boxes keep the target (a read-back can differ by a unit)."""
        x, y = position
        self.readback_label.setText(f"position: ({x}, {y}) read back")
        log.info("galvo at (%d, %d)", x, y)

    def _device_failed(self, exc: BaseException) -> None:
        show_error(self, "A device command failed", exc)

    def _apply_exposure(self) -> None:
        seconds = self.exposure.value()
        self._command(lambda: self.session.set_exposure(seconds), None, self._device_failed)

    def _apply_gain(self) -> None:
        gain = self.gain.value()
        self._command(lambda: self.session.set_gain(gain), None, self._device_failed)

    def _apply_laser(self) -> None:
        enabled, watts = self.laser_on.isChecked(), self.laser_mw.value() / 1e3
        work = lambda: self.session.set_laser(enabled=enabled, power_w=watts)  # noqa: E731
        self._command(work, self._laser_done, self._laser_failed)

    def _laser_done(self, result: tuple[bool, float, bool]) -> None:
        enabled, watts, interlock = result
        log.info("laser %s at %s", "on" if enabled else "off", format_watts(watts))
        self.interlock_label.setText("interlock: closed" if interlock else "interlock: OPEN (laser blocked)")
        if enabled != self.laser_on.isChecked():
            self.laser_on.blockSignals(True)
            self.laser_on.setChecked(enabled)
            self.laser_on.blockSignals(False)

    def _laser_failed(self, exc: BaseException) -> None:
        self.laser_on.blockSignals(True)
        self.laser_on.setChecked(False)
        self.laser_on.blockSignals(False)
        show_error(self, "The laser command failed", exc)

    def jog(self, dx: int, dy: int) -> None:
        """Move the galvo by one jog step in x and/or y (command units)."""
        step = int(self.jog_step.currentText())
        self.galvo_x.setValue(self.galvo_x.value() + dx * step)
        self.galvo_y.setValue(self.galvo_y.value() + dy * step)
        self._apply_position()

    def _show_position_problem(self) -> None:
        problems = [box.problem() for box in (self.galvo_x, self.galvo_y) if box.problem()]
        self.position_problem.setText("; ".join(problems))
        self.go_button.setEnabled(not problems)

    def _apply_position(self) -> None:
        """Move to the boxes' target; a target outside the galvo's range is not sent (the panel says why)."""
        if not (self.galvo_x.allowed() and self.galvo_y.allowed()):
            self._show_position_problem()
            log.warning("%s", self.position_problem.text())
            return
        x, y = self.galvo_x.value(), self.galvo_y.value()
        self._command(lambda: self.session.move_galvo(x, y), self._show_position, self._device_failed)

    # --- live view --------------------------------------------------------------------------------
    def _live_toggled(self, on: bool) -> None:
        if on:
            self._request_live_frame()

    def _request_live_frame(self) -> None:
        # One grab outstanding at a time: a slow camera slows the live view, it never queues up.
        if self._live_pending or self.connected is None or self._locked or not self.live_box.isChecked():
            return
        self._live_pending = True
        self.tasks.submit(self.session.grab, self._live_frame, self._live_failed)

    def _live_frame(self, frame: Frame) -> None:
        self._live_pending = False
        self.live_frames.put(frame)
        QTimer.singleShot(LIVE_INTERVAL_MS, self._request_live_frame)

    def _live_failed(self, exc: BaseException) -> None:
        self._live_pending = False
        self.live_box.setChecked(False)
        show_error(self, "The live view stopped: grabbing a frame failed", exc)
