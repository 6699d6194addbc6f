"""``python -m hexajax.cli``: the ``hexajax`` command."""

import sys

from hexajax.cli import entry

sys.exit(entry())
