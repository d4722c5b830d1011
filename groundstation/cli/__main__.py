"""``python -m groundstation.cli``: the ``groundstation`` command."""

import sys

from groundstation.cli.parser import main

if __name__ == "__main__":
    sys.exit(main())
