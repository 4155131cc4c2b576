"""frischd: the daemon hosting named estimator sessions over zenoh.

The public API: :class:`Daemon` (its parts and their start/stop order),
:class:`DaemonConfig` and :class:`Limits`, the session :class:`Registry`,
:class:`Session`, the :class:`Queries` handlers and :class:`DaemonError`.
``frischd`` itself is :func:`frisch.service.main.main`.
"""

import os

# Estimators work on small matrices: threaded BLAS only adds contention with the
# zenoh and ingest threads (measured 10-30x slower later calls under load).
# Set before numpy is first imported by the daemon; an explicit setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from .config import DaemonConfig, Limits  # noqa: E402  (after the BLAS settings)
from .daemon import Daemon  # noqa: E402
from .errors import DaemonError  # noqa: E402
from .queries import Queries  # noqa: E402
from .registry import Registry  # noqa: E402
from .session import Session  # noqa: E402

__all__ = ["Daemon", "DaemonConfig", "DaemonError", "Limits", "Queries", "Registry", "Session"]
