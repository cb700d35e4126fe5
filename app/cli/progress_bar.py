"""The commands' progress bars: tqdm on stderr, fed by the library's ``progress(done, total)`` callbacks."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from tqdm import tqdm


@contextmanager
def progress_bar(
    desc: str, unit: str, *, total: int = 0, leave: bool = True
) -> Iterator[Callable[[int, int], None]]:
    """A bar on stderr while the block runs; yields the ``progress(done, total)`` callback that moves it.

    It appears after half a second (runs shorter than that print nothing) and ends with its final count
    and a newline, so what the command prints next starts a line of its own. (Setting ``n`` and calling
    ``refresh()`` instead, as the commands did, leaves tqdm thinking it never drew: no final state, no
    newline.) A count that goes back (a second pass) starts the bar again.
    """
    with tqdm(total=total, unit=unit, desc=desc, file=sys.stderr, delay=0.5, leave=leave) as bar:

        def progress(done: int, total: int) -> None:
            if bar.total != total:
                bar.total = total  # not reset(): it draws at once, before the delay, and as if never drawn
                if done < bar.n:
                    bar.n = bar.last_print_n = 0
            bar.update(done - bar.n)

        yield progress
        if bar.last_print_t < bar.start_t + bar.delay <= bar._time():
            # The updates all came early but the run went on past the delay (process writes its preview
            # after the last block): draw once, so that closing shows the final count and a newline.
            bar.refresh()
            bar.last_print_t = bar._time()
