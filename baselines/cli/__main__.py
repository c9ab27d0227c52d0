"""``python -m baselines.cli``: the ``ffire`` command."""

import sys

from baselines.cli import main

sys.exit(main())
