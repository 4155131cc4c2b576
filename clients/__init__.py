"""Frisch clients: the Python client, the ``frisch`` CLI, load generator, plots, live view.

Speaks only the wire format (:mod:`frisch.wire`); never imports ``service``.

==========================  ===================================================
``frisch.clients``          :class:`Client`, :class:`FrischError`,
                            :data:`DEFAULT_ENDPOINT`, :func:`zenoh_config` (the
                            one zenoh configuration every client opens)
``frisch.clients.cli``      the ``frisch`` command: parser and commands
``frisch.clients.loadgen``  ``frisch loadgen``: load tests of a daemon
``frisch.clients.plot``     ``frisch plot``: PNG pictures of estimates
``frisch.clients.view``     terminal formatting: estimate summaries, tables,
                            sparklines, the ``frisch watch`` live view
==========================  ===================================================
"""

from ._zenoh import DEFAULT_ENDPOINT, zenoh_config
from .client import Client, FrischError

__all__ = ["DEFAULT_ENDPOINT", "Client", "FrischError", "zenoh_config"]
