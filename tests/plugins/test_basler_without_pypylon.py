"""Without pypylon (no basler extra) the basler-camera plugin is listed as failed, with what to install."""

import subprocess
import sys

# pypylon hidden from the import system, as on a machine without the basler extra (this runs with or
# without it installed).
HIDDEN = "import sys; sys.modules['pypylon'] = None"
PLUGINS = "from dualstage.app.cli.main import main; sys.exit(main(['plugins']))"


def test_without_pypylon_the_plugin_is_listed_as_failed_with_the_reason():
    code = f"{HIDDEN}; {PLUGINS}"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
    (row,) = [line for line in result.stdout.splitlines() if line.startswith("basler-camera")]
    assert "FAILED" in row
    assert "pypylon (Basler's pylon SDK for Python) is not installed: pip install 'dualstage[basler]'" in row
    assert "opencv-camera" in result.stdout and "1 failed" in result.stdout
