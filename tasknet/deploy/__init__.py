"""Everything that starts processes or touches files: CLI, launcher, records, figures."""

import os

# One BLAS thread per process, set before numpy loads: the matrices here are n x n with n = 4 (N x N
# once at start-up), and an idle OpenBLAS worker spins ~90 ms of CPU after each call that woke it --
# 300 nodes' start-up eigh alone kept both cores busy for ~30 s.  (Measured: a forked node's CPU to
# its first wait 150 -> 20 ms.)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
