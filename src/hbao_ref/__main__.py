"""``python -m hbao_ref`` is the ``hbao-ref`` command line."""

import sys

from .cli import main

sys.exit(main())
