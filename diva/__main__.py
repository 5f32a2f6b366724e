"""``python -m diva``: the ``diva`` command."""

import sys

from diva.cli import main

sys.exit(main())
