"""The calibration wizard's sphere pages: take the object out before the steps, put it back after them.

On an instrument whose software can move the object (``Instrument.contents``: the virtual stage) the
button does it, in the wizard's device queue; on a rig without, the operator does it by hand and the
button is their word that it is done. The wizard's model (``CalibrationWizardModel.sphere``) records
which; no step runs until the sphere is empty, and Save waits until the object is back.
"""

from __future__ import annotations

from collections.abc import Callable
from html import escape

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QHBoxLayout, QLabel, QPushButton, QVBoxLayout, QWidget

from dualstage.instrument.sphere_contents import PUT_BACK, TAKE_OUT, SphereContents, contents_text

from .steady_label import steady_label


class QtSphereContentsBox(QWidget):
    """What to do to the sphere (``take_out``: before the steps, else after them), the sphere's state and
    one button. ``act()`` is called on a press (the wizard moves the object or records the word)."""

    def __init__(self, contents: SphereContents | None, *, take_out: bool, act: Callable[[], None]) -> None:
        super().__init__()
        self.contents, self.take_out = contents, take_out
        self.setObjectName("sphere-take-out" if take_out else "sphere-put-back")
        todo = TAKE_OUT if take_out else PUT_BACK
        why = (
            "Every calibration step needs the sphere empty and closed: an object hides laser spots on the "
            "wall, and its light is not the uniform bounce light the steps measure."
            if take_out
            else "Scans need the object in the sphere again."
        )
        if contents is not None:
            button = "Take the object out" if take_out else "Put the object back"
            how = "This instrument moves the object itself: press the button."
        else:
            button = "The sphere is empty and closed" if take_out else "The object is back in the sphere"
            how = "Do it by hand, then press the button to say it is done."
        self.instructions = QLabel(f"<b>{escape(todo)}</b> {escape(why)} {escape(how)}")
        self.instructions.setWordWrap(True)
        self.button = QPushButton(button)
        self.button.setObjectName("sphere-button")
        self.button.clicked.connect(act)
        self.state_label = steady_label()
        self.state_label.setTextFormat(Qt.TextFormat.RichText)  # escaped text, an error in colour
        row = QHBoxLayout()
        row.addWidget(self.button)
        row.addWidget(self.state_label, 1)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.instructions)
        layout.addLayout(row)

    def show_state(self, done: bool, *, busy: bool = False, error: str = "") -> None:
        """``done``: this box's part is done; ``busy``: the instrument is moving the object."""
        self.button.setEnabled(not done and not busy)
        if error:
            self.state_label.setText(f"<span style='color:#c62828'>{escape(error)}</span>")
        elif busy:
            self.state_label.setText("moving the object\u2026")
        elif done:
            self.state_label.setText(
                "Done: the sphere is empty. Press Next." if self.take_out else "Done: the object is back."
            )
        else:
            self.state_label.setText(f"Now: {escape(contents_text(self.contents))}.")
