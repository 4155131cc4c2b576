"""Frisch: errors-in-variables (Frisch scheme) estimators as a streaming service over zenoh.

One import package with four parts, each a folder of the repository:

- :mod:`frisch.estimators` -- the mathematics (no I/O, no threads, no zenoh);
- :mod:`frisch.wire` -- key space, payload schemas and codecs;
- :mod:`frisch.service` -- the daemon ``frischd``;
- :mod:`frisch.clients` -- the Python client, the ``frisch`` CLI, load generator, plots.

>>> import frisch
>>> frisch.__version__ == __import__("importlib.metadata").metadata.version("frisch-eiv")
True
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("frisch-eiv")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
