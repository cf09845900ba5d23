"""``python -m twinrotor.cli`` (the same as ``twinrotor``)."""

import sys

from twinrotor.cli import main

sys.exit(main())
