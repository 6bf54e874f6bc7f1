"""``python -m trajdb.cli``: the ``trajdb`` command."""

import sys

from trajdb.cli import main

sys.exit(main())
