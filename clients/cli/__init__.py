"""The ``frisch`` command: sessions, feeds, estimates, live views, plots, benchmarks, load tests.

Every command that talks to a daemon takes ``--connect ENDPOINT``,
``--prefix``, ``--timeout`` and ``--zenoh-config``. Exit codes: 0 success, 1
nothing matched (or rows rejected / lost), 2 an error reply or a bad value,
3 plotting without matplotlib, 130 interrupted, 141 broken pipe.

>>> from frisch.clients.cli import main
>>> main(["get", "plant/**", "--json"])                 # doctest: +SKIP
"""

from ._parser import build_parser, main

__all__ = ["build_parser", "main"]
