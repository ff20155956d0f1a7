"""Progress display (issue 12): plain lines per 10 % off a terminal, one tqdm line on one."""
from __future__ import annotations

import io
import re

from imftc_common.progress import Progress


class Clock:
    """A controllable monotonic clock (s)."""

    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_not_a_terminal_one_line_per_10_percent_with_rate_and_eta():
    out, clock = io.StringIO(), Clock()
    p = Progress(5001, 'graph ekf', file=out, clock=clock)
    assert not p.tty                       # a StringIO is not a terminal
    for k in range(1, 5002):               # 1000 steps/s, updated every step
        clock.t += 1e-3
        p.update_to(k)
    p.close()
    lines = out.getvalue().splitlines()
    assert len(lines) == 10                # 10 %, 20 %, ... 90 %, then 'done'
    for i, line in enumerate(lines[:-1], start=1):
        m = re.fullmatch(r'graph ekf: +(\d+)% \((\d+)/5001 steps\), (\d+) steps/s, ETA (.+)', line)
        assert m, line
        assert int(m.group(1)) == 10 * i
        assert int(m.group(3)) == 1000     # the rate of the constant-speed clock above
        # ETA = steps left / rate, shown to the second: e.g. at 10 %, 4500 steps left -> 4.5 s
        left = (5001 - int(m.group(2))) / 1000
        eta = re.fullmatch(r'(\d+) s', m.group(4))
        assert eta and abs(int(eta.group(1)) - left) <= 0.5 + 1e-9, line
    assert re.fullmatch(r'graph ekf: done: 5001/5001 steps in 5 s \(1000 steps/s\)', lines[-1])


def test_coarse_updates_skip_marks_but_never_repeat_one():
    out, clock = io.StringIO(), Clock()
    p = Progress(100, 'replay', file=out, clock=clock)
    for n in (5, 35, 36, 99):              # jumps over several 10 % marks at once
        clock.t += 1.0
        p.update_to(n)
    p.close()
    lines = out.getvalue().splitlines()
    assert [re.search(r'(\d+)%', ln).group(1) for ln in lines[:-1]] == ['35', '99']
    assert 'ETA' in lines[0] and 'ETA' in lines[1]


def test_interrupted_run_says_where_it_stopped():
    out, clock = io.StringIO(), Clock()
    p = Progress(1000, 'graph lo', file=out, clock=clock)
    clock.t += 2.0
    p.update_to(250)
    p.close()
    p.close()                               # idempotent
    lines = out.getvalue().splitlines()
    assert lines[-1] == 'graph lo: stopped at 25%: 250/1000 steps in 2 s (125 steps/s)'
    assert len(lines) == 2                  # one jump past 10 % and 20 %: one line; the end


def test_terminal_is_one_updating_tqdm_line_with_eta():
    out = io.StringIO()
    p = Progress(1000, 'graph lo', file=out, tty=True)
    for k in range(0, 1001, 100):
        p.update_to(k)
    p.close()
    text = out.getvalue()
    assert '\n' not in text.rstrip('\n')    # carriage returns redraw one line
    assert '\r' in text and '1000/1000' in text and 'steps/s' in text
    assert re.search(r'<\d+:\d+', text)      # tqdm's "elapsed<remaining" ETA field


def test_a_bar_closed_later_reports_when_it_was_done():
    out, clock = io.StringIO(), Clock()
    p = Progress(100, 'LO-FTC', file=out, clock=clock)
    clock.t += 4.0
    p.update_to(100)
    clock.t += 30.0                         # e.g. waiting for the other graph
    p.close()
    assert out.getvalue().splitlines()[-1] == 'LO-FTC: done: 100/100 steps in 4 s (25 steps/s)'


def test_other_output_goes_between_the_progress_lines():
    for tty in (False, True):
        out = io.StringIO()
        p = Progress(10, 'run_graph', file=out, tty=tty)
        p.update_to(5)
        p.write('run_graph: live view in Foxglove: ws://127.0.0.1:8765')
        p.update_to(10)
        p.close()
        lines = [ln.split('\r')[-1] for ln in out.getvalue().splitlines()]
        assert 'run_graph: live view in Foxglove: ws://127.0.0.1:8765' in lines, (tty, lines)
