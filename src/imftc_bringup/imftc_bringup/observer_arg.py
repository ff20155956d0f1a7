"""Check a script's observer argument against the registry (exit 2 with one line otherwise).

    python -m imftc_bringup.observer_arg PROG NAME      # e.g. reobserve mras
    python -m imftc_bringup.observer_arg --list         # the registered names, one line
"""
from __future__ import annotations

import sys

from imftc_observers.registry import name_error, observer_types


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv == ['--list']:
        print(' '.join(observer_types()))
        return 0
    if len(argv) != 2:
        print('usage: python -m imftc_bringup.observer_arg PROG NAME | --list', file=sys.stderr)
        return 2
    prog, name = argv
    err = name_error(name)
    if err:
        print(f'{prog}: {err}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
