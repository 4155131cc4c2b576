"""frischd: the daemon hosting named estimator sessions over zenoh."""

import os

# Estimators work on small matrices: threaded BLAS only adds contention with the
# zenoh and ingest threads (measured 10-30x slower later calls under load).
# Set before numpy is first imported by the daemon; an explicit setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
