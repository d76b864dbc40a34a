"""Imported first in a local chunk worker: one BLAS thread per process (the workers are the parallelism).

Without it every worker's OpenBLAS starts a thread per core, and the simulator tables' matrix
exponentials of two workers on two cores ran 15 times slower (measured). Dask's nanny sets the same
variables for its workers (``distributed.nanny.pre-spawn-environ``).
"""

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
