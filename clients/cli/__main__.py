"""``python -m frisch.clients.cli``: the ``frisch`` command."""

import sys

from . import main

if __name__ == "__main__":
    sys.exit(main())
