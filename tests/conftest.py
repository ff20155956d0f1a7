"""Shared pytest set-up: the core modules are importable straight from src/ (no build needed)."""
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
for pkg in sorted((ROOT / 'src').iterdir()):
    if (pkg / 'package.xml').exists() and str(pkg) not in sys.path:
        sys.path.insert(0, str(pkg))


# ---------------------------------------------------------------------------------------------
# The bad-input table (docs/bad_inputs.md) is produced by the tests that check the responses:
# a test adds a row, once its assertions have passed, with `bad_inputs.add(kind, what, response)`;
# at the end of the session the rows are written to $IMFTC_BAD_INPUTS_TABLE when it is set
# (scripts/bad_inputs.sh), so that an ordinary test run leaves docs/ alone.
# ---------------------------------------------------------------------------------------------
import os  # noqa: E402

import pytest  # noqa: E402

_BAD_INPUT_ROWS = []


class _BadInputs:
    def __init__(self, nodeid):
        self.nodeid = nodeid

    def add(self, kind: str, what: str, response: str) -> None:
        import re
        tmp = re.compile(r'/tmp/pytest-of-[^/]+/pytest-\d+/[^/ ]+')  # a test's own directory
        def clean(text):
            return tmp.sub('<tmp>', text).replace(str(ROOT) + '/', '')
        _BAD_INPUT_ROWS.append((kind, clean(what), clean(response), self.nodeid))


@pytest.fixture
def bad_inputs(request):
    """Collector of bad-input table rows (kind, input tried, response checked)."""
    return _BadInputs(request.node.nodeid)


def pytest_sessionfinish(session, exitstatus):
    out = os.environ.get('IMFTC_BAD_INPUTS_TABLE')
    if not out or not _BAD_INPUT_ROWS:
        return
    order = {'file': 0, 'argument': 1, 'message': 2, 'signal': 3}
    rows = sorted(_BAD_INPUT_ROWS, key=lambda r: (order.get(r[0], 9), r[3], r[1]))
    esc = lambda s: s.replace('|', '\\|')  # noqa: E731
    lines = ['# Bad inputs and the responses (generated: do not edit)', '',
             'Every row was added by the test named in its last column after that test had '
             'checked the response (`bash scripts/bad_inputs.sh` reruns them and rewrites this '
             f'file). {len(rows)} rows; session exit status {int(exitstatus)}.', '',
             '| kind | bad input | response (checked) | test |', '|---|---|---|---|']
    lines += [f'| {k} | {esc(w)} | {esc(r)} | `{t}` |' for k, w, r, t in rows]
    with open(out, 'w') as f:
        f.write('\n'.join(lines) + '\n')
