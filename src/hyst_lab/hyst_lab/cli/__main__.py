"""``python -m hyst_lab.cli``: the ``hyst`` command."""

import sys

from hyst_lab.cli import main

sys.exit(main())
