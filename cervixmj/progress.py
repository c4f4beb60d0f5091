"""Progress of a long command on stderr: tqdm's bar on a terminal, a few plain lines in a log.

A bar redraws itself with carriage returns, thousands of times a run; written to a file
(``make demo > log 2>&1``) that is hundreds of lines of noise. Off a terminal a
:class:`Progress` prints one line when the work starts, one at each quarter and one when it
ends.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

from tqdm import tqdm

#: fractions of the total at which a log gets a line (besides the start and the end)
QUARTERS = (0.25, 0.5, 0.75)


class Progress:
    """Work done out of ``total`` (in ``unit``, shown with ``decimals``), as it advances.

    Drive it with :meth:`update_to` (absolute, e.g. simulated hours), :meth:`advance`
    (counts), or call it as ``progress(done, total)``, as sweeps and renders report. A
    total not known yet (None) is taken from the first call that gives one.
    """

    def __init__(self, desc: str, total: float | None, unit: str, *, decimals: int = 0,
                 stream: TextIO | None = None):
        self.desc, self.total, self.unit = desc, total, unit
        self.stream = sys.stderr if stream is None else stream
        self.done, self.text = 0.0, ""
        self._fmt = f"{{:.{decimals}f}}"
        self._start = time.perf_counter()
        self._quarters = 0  # quarters passed and printed
        self._closed = False
        self._bar: tqdm | None = None
        if _is_terminal(self.stream):
            n = f".{decimals}f"
            self._bar = tqdm(total=total, desc=desc, unit=unit, leave=False, file=self.stream,
                             bar_format=f"{{desc}}: {{percentage:3.0f}}%|{{bar}}| {{n:{n}}}/"
                                        f"{{total:{n}}} {{unit}} {{postfix}}")
        elif total is not None:
            self._started()

    def _started(self) -> None:
        self._line(f"started, {self._fmt.format(self.total)} {self.unit} to go")

    def _line(self, text: str) -> None:
        print(f"{self.desc}: {text}", file=self.stream, flush=True)

    def _of_total(self) -> str:
        return f"{self._fmt.format(self.done)}/{self._fmt.format(self.total)} {self.unit}"

    def update_to(self, done: float, total: float | None = None) -> None:
        if total is not None and total != self.total:
            known = self.total is not None
            self.total = total
            if self._bar is not None:
                self._bar.total = total
            elif not known:
                self._started()
        step, self.done = done - self.done, done
        if self._bar is not None:
            self._bar.update(step)
            return
        if not self.total:
            return
        passed = sum(done >= q * self.total for q in QUARTERS)
        if passed > self._quarters:
            self._quarters = passed
            tail = f" {self.text}" if self.text else ""
            self._line(f"{100 * done / self.total:3.0f}% ({self._of_total()}){tail}")

    def advance(self, n: float = 1) -> None:
        self.update_to(self.done + n)

    def note(self, text: str) -> None:
        """What is being worked on now (the bar's postfix; the next plain line's tail)."""
        self.text = text
        if self._bar is not None:
            self._bar.set_postfix_str(text)

    def __call__(self, done: float, total: float) -> None:
        self.update_to(done, total)

    def close(self, failed: bool = False) -> None:
        """End the bar, or print the last plain line (not after a failure: the command's
        error line is then the last one)."""
        if self._closed:
            return
        self._closed = True
        if self._bar is not None:
            self._bar.close()
        elif not failed and self.total is not None:
            self._line(f"done, {self._of_total()} in {time.perf_counter() - self._start:.1f} s")

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(failed=exc_type is not None)


def _is_terminal(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False
