"""numba for the numerical kernels (imftc_*/*_kernel.py): the one place that imports it.

Not in the paper (implementation, issue 9). The kernels are ``njit(signature, cache=True)``:
compiled, or loaded from the on-disk cache, when their module is imported, i.e. before a node
announces itself ready. The cache is NUMBA_CACHE_DIR/imftc-<stamp of every kernel source>
(jit_cache.py: numba itself does not notice a changed callee in another file), set here before
numba is imported. No fastmath anywhere:
the kernels must keep Python's operation order (bitwise-equal bags).

Importing numba creates ~55,000 long-lived objects (its type system, registries). Python's
full collections and the collection at interpreter exit traverse all of them: a node process
with the kernels loaded took 0.4-1.7 s to exit after SIGINT (measured, loaded 2-core
machine; 0.08 s without numba), which made run_graph miss its 2 s stop after a killed node
(tests/graph/test_graph.py). They are therefore collected once and moved to the permanent
generation (gc.freeze) right after the import: exit 0.19-0.29 s. What is frozen is what is
alive at that point (modules imported so far and their objects, alive to the end anyway);
garbage is collected first, so the freeze keeps nothing alive that would have been freed.
"""
from __future__ import annotations

import gc
import os

from imftc_common.jit_cache import cache_dir

os.environ['NUMBA_CACHE_DIR'] = cache_dir()

from numba import njit  # noqa: E402  (after NUMBA_CACHE_DIR: numba reads it at import)

gc.collect()
gc.freeze()

__all__ = ['njit']
