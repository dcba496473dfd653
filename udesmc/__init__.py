"""udesmc: sliding mode control with an uncertainty and disturbance estimator.

A MuJoCo testbed for the boundary-layer SMC + UDE of Suryawanshi, Shendge and
Phadke (Int. J. Dynam. Control, 2016) on the Quanser rotary flexible joint.
The package's layers and where each concept lives: ``docs/architecture.md``.
"""

import os as _os

# The testbed's matrix products are tiny; multi-threaded OpenBLAS spends milliseconds waking its
# threads for each on a loaded machine (a 5x5 expm: 8 ms against 0.013 ms on one thread;
# docs/assumptions.md, [perf]). OpenBLAS reads the variable when numpy loads it, so this holds
# when udesmc is imported first (the ``udesmc`` command, the tests); a value set by the user wins.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# numba's LLVM level for the compiled loop (udesmc/jit.py, OPT_LEVEL): -O1 compiles in 18 s, not 25 s,
# and runs as fast; set here, like the line above, so that it holds however numba is first imported
_os.environ.setdefault("NUMBA_OPT", "1")

__version__ = "0.1.0"
