"""Progress of long work that also shows in logs: a tqdm bar on a terminal, plain lines everywhere else.

When the stream is not a terminal (CI logs, ``nohup``, a captured stderr) a bar would print nothing until the end,
so :class:`Progress` writes one line ``DESC: 12/40 scenes (30 %), 1.5 scenes/s, 0:00:19 left`` after the first item,
then at most every ``every_s`` seconds, and one at the end. Shared by every long command of both packages.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import IO

__all__ = ["Progress"]


def _clock_text(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


class Progress:
    """``with Progress(total, "synth", "scene") as p: ... p.update()``; ``postfix`` (dict) shows the latest figures.

    ``enabled=False`` prints nothing. ``tty``: force terminal (bar) or log (lines) mode; default: the stream's own
    ``isatty()``. ``clock``: seconds (tests)."""

    def __init__(self, total: int, desc: str, unit: str = "item", stream: IO[str] | None = None,
                 every_s: float = 30.0, enabled: bool = True, tty: bool | None = None, initial: int = 0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.total, self.desc, self.unit, self.every_s = int(total), desc, unit, float(every_s)
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = bool(enabled) and self.total > initial
        self.clock = clock
        self.done = self.start_done = int(initial)
        self.t0 = self.last = clock()
        self.lines = 0
        self.postfix: dict[str, str] = {}
        self.bar = None
        is_tty = tty if tty is not None else bool(getattr(self.stream, "isatty", lambda: False)())
        if self.enabled and is_tty:
            from tqdm import tqdm

            self.bar = tqdm(total=self.total, initial=initial, desc=desc, unit=unit, file=self.stream,
                            dynamic_ncols=True)

    def update(self, n: int = 1, **postfix) -> None:
        self.done += n
        if postfix:
            self.postfix = {k: str(v) for k, v in postfix.items()}
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.update(n)
            if postfix:
                self.bar.set_postfix(self.postfix)
            return
        now = self.clock()
        if self.lines == 0 or now - self.last >= self.every_s or self.done >= self.total:
            self._line(now)

    def _line(self, now: float) -> None:
        self.last = now
        self.lines += 1
        elapsed = max(now - self.t0, 1e-9)
        rate = (self.done - self.start_done) / elapsed
        pct = 100.0 * self.done / self.total
        parts = [f"{self.desc}: {self.done}/{self.total} {self.unit}s ({pct:.0f} %)"]
        if self.done > self.start_done:
            parts.append(f"{rate:.3g} {self.unit}s/s" if rate >= 1 else f"{1 / rate:.3g} s/{self.unit}")
            if self.done < self.total:
                parts.append(f"{_clock_text((self.total - self.done) / rate)} left")
            else:
                parts.append(f"{_clock_text(elapsed)} in all")
        parts += [f"{k} {v}" for k, v in self.postfix.items()]
        print(", ".join(parts), file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
