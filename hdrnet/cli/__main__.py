"""``python -m hdrnet.cli``: the ``hdrnet`` console script."""

import sys

from hdrnet.cli import main

sys.exit(main())
