"""``python -m vsa_arm_bringup.cli``: the ``vsa_arm`` command."""

import sys

from . import main

sys.exit(main())
