"""``python -m wpmec_bringup.cli``: the ``wpmec`` command."""
import sys

from . import main

sys.exit(main())
