"""Progress of a long command, readable by a person: the one progress display of every tool.

Not in the paper (issue 12). On a terminal: one updating line (tqdm: done/total steps, steps/s,
elapsed and ETA), one line per bar when several run at once (``position``). Elsewhere (CI logs,
pipes, files) an updating line would be noise, so a plain line is printed each time another 10 %
is done, with the rate and the ETA, and one at the end: at most 11 lines per bar.

    with Progress(total=N + 1, desc='graph lo') as p:
        for k in ...:
            p.update_to(k + 1)
"""
from __future__ import annotations

import sys
import time


def _clock_text(seconds: float) -> str:
    s = int(round(seconds))
    return f'{s // 60}:{s % 60:02d}' if s >= 60 else f'{s} s'


class Progress:
    """Progress of `total` units (steps by default) written to `file` (default stderr).

    ``tty`` overrides the terminal test (``file.isatty()``); ``clock`` is the time source
    (monotonic seconds), injectable for tests; ``every`` is the fraction between two plain lines.
    """

    def __init__(self, total: int, desc: str, *, unit: str = 'steps', file=None, tty=None,
                 position=None, every: float = 0.1, clock=time.monotonic):
        self.total = max(int(total), 1)
        self.desc = desc
        self.unit = unit
        self.file = sys.stderr if file is None else file
        self.clock = clock
        self.every = every
        self.n = 0
        self.t0 = clock()
        self.closed = False
        self._first = None       # (time, n) of the first update
        self.note = ''           # shown after the counts (e.g. '2 failed')
        self._shown_note = ''
        self._t_end = None       # time the total was reached
        if tty is None:
            isatty = getattr(self.file, 'isatty', None)
            tty = bool(isatty and isatty())
        self.tty = tty
        self._bar = None
        self._next_mark = 1      # next multiple of `every` to report (plain mode)
        if tty:
            from tqdm import tqdm
            self._bar = tqdm(total=self.total, desc=desc, unit=unit, file=self.file,
                             position=position, leave=True, dynamic_ncols=True,
                             mininterval=0.5, smoothing=0.1)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _now(self) -> float:
        return self._t_end if self._t_end is not None else self.clock()

    def rate(self) -> float:
        """Units per second since the first update (start-up before it is not the rate)."""
        if self._first is not None and self.n > self._first[1]:
            dt = self._now() - self._first[0]
            if dt > 0:
                return (self.n - self._first[1]) / dt
        dt = self._now() - self.t0
        return self.n / dt if dt > 0 else 0.0

    def eta(self) -> float:
        r = self.rate()
        return (self.total - self.n) / r if r > 0 else float('inf')

    def update_to(self, n: int) -> None:
        """Set the number of units done (monotone; values above `total` are clamped)."""
        n = min(int(n), self.total)
        if n <= self.n:
            return
        if self._first is None:
            self._first = (self.clock(), n)
        if n == self.total:
            self._t_end = self.clock()     # a bar closed later still says when it was done
        if self._bar is not None:
            if self.note != self._shown_note:
                self._bar.set_postfix_str(self.note, refresh=False)
                self._shown_note = self.note
            self._bar.update(n - self.n)
            self.n = n
            return
        self.n = n
        frac = n / self.total
        if frac >= self._next_mark * self.every and n < self.total:
            while frac >= self._next_mark * self.every:
                self._next_mark += 1
            eta = self.eta()
            eta_text = _clock_text(eta) if eta != float('inf') else '?'
            note = f', {self.note}' if self.note else ''
            self._line(f'{100 * frac:3.0f}% ({n}/{self.total} {self.unit}), '
                       f'{self.rate():.0f} {self.unit}/s, ETA {eta_text}{note}')

    def update(self, dn: int = 1) -> None:
        self.update_to(self.n + dn)

    def write(self, text: str) -> None:
        """Print a line of other output without breaking the updating line."""
        if self._bar is not None:
            self._bar.write(text, file=self.file)
        else:
            print(text, file=self.file, flush=True)

    def _line(self, text: str) -> None:
        print(f'{self.desc}: {text}', file=self.file, flush=True)

    def close(self) -> None:
        """Final line (plain mode: 'done' with the total time; an incomplete run says so)."""
        if self.closed:
            return
        self.closed = True
        if self._bar is not None:
            self._bar.close()
            return
        dt = self._now() - self.t0
        what = 'done' if self.n >= self.total else f'stopped at {100 * self.n / self.total:.0f}%'
        note = f', {self.note}' if self.note else ''
        self._line(f'{what}: {self.n}/{self.total} {self.unit} in {_clock_text(dt)} '
                   f'({self.rate():.0f} {self.unit}/s){note}')
