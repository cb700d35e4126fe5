"""The commands' progress bars: nothing for a quick run; otherwise the final count, then a newline."""

import time

from dualstage.app.cli.progress_bar import progress_bar


def test_a_quick_run_prints_nothing(capsys):
    with progress_bar("relighting", "block") as progress:
        for done in range(5):
            progress(done, 4)
    assert capsys.readouterr().err == ""


def test_a_slow_run_ends_with_its_final_count_and_a_newline(capsys):
    with progress_bar("relighting", "block") as progress:
        progress(0, 4)
        time.sleep(0.6)  # past the bar's half-second delay
        for done in range(1, 5):
            progress(done, 4)
    err = capsys.readouterr().err
    assert err.endswith("\n") and "4/4" in err.splitlines()[-1].split("\r")[-1]
    assert "0/4" not in err  # nothing drawn before the delay


def test_a_second_pass_starts_the_count_again(capsys):
    with progress_bar("processing", "block") as progress:
        progress(0, 4)
        time.sleep(0.6)
        progress(4, 4)
        progress(0, 6)  # the float32 pass after a float16 overflow
        progress(6, 6)
    assert "6/6" in capsys.readouterr().err.splitlines()[-1].split("\r")[-1]


def test_a_run_whose_counting_ends_early_still_ends_with_its_count(capsys):
    # dualstage process: every block done within the delay, then seconds of writing the preview cache.
    with progress_bar("processing", "block") as progress:
        for done in range(5):
            progress(done, 4)
        time.sleep(0.6)
    err = capsys.readouterr().err
    assert err.endswith("\n") and "4/4" in err.splitlines()[-1].split("\r")[-1]
