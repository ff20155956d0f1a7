"""Where numba caches the kernels: ``<base>/imftc-<stamp>`` (no numba import here).

Not in the paper (implementation, issue 9). numba keys a cache entry by the source file of its
own function only: a cached kernel that calls a kernel of another file (controller_step ->
ftc_kernel, the observer stage -> lo_kernel/ekf_kernel, fused._loop -> every stage kernel)
keeps running the old machine code of the callee after that file is edited (numba docs, "Cache
invalidation fails to recognize changes in functions defined in a different file"; reproduced
here). The stamp is a hash of every kernel source of the checkout (``*_kernel.py``,
``fused.py``, this file and jit.py), of numba's version and of Python's, so any change gets a
fresh directory, whatever starts the process (a script, pytest, a node started by hand), and
nothing else in a user's NUMBA_CACHE_DIR is touched. ``base``: NUMBA_CACHE_DIR, else the
checkout's ``.numba_cache``.
"""
from __future__ import annotations

import hashlib
import os
import pathlib
import sys

# src/<package>/<package>/this file (the colcon build's symlinks resolve to the sources)
_SRC = pathlib.Path(__file__).resolve().parents[2]
PREFIX = 'imftc-'


def kernel_sources():
    """The files whose change must give a fresh cache, sorted."""
    files = set(_SRC.glob('*/*/*_kernel.py')) | set(_SRC.glob('*/*/fused.py'))
    here = pathlib.Path(__file__).resolve()
    files |= {here, here.with_name('jit.py')}
    return sorted(files)


def stamp() -> str:
    from importlib.metadata import version
    h = hashlib.sha256()
    for f in kernel_sources():
        h.update(f.relative_to(_SRC).as_posix().encode() + b'\0' + f.read_bytes() + b'\0')
    h.update(f"numba {version('numba')} python {sys.version}".encode())
    return h.hexdigest()[:16]


def cache_dir(base=None) -> str:
    """The cache directory of this checkout's kernels (an ``imftc-<stamp>`` directory given as
    ``base``, e.g. inherited from a parent process, is used as it is)."""
    base = base or os.environ.get('NUMBA_CACHE_DIR') or str(_SRC.parent / '.numba_cache')
    s = stamp()
    if os.path.basename(os.path.normpath(base)) == PREFIX + s:
        return base
    return os.path.join(base, PREFIX + s)


if __name__ == '__main__':       # scripts/env.sh: the directory, for its warm-up marker
    print(cache_dir())
