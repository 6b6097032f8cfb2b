"""``python -m hdrnet.demo``: the spelling ``make demo`` and the README use for ``hdrnet demo``
(:mod:`hdrnet.cli.demo`)."""

import sys

from hdrnet.cli.demo import main

if __name__ == "__main__":
    sys.exit(main(prog="python -m hdrnet.demo"))
