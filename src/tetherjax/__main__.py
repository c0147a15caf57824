"""``python -m tetherjax``: the console script's launcher (``tetherjax_cli``)."""

import sys

from tetherjax_cli import main

sys.exit(main())
