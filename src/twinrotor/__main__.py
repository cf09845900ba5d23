"""``python -m twinrotor`` (the same as ``twinrotor``)."""

import sys

from twinrotor.cli import main

sys.exit(main())
