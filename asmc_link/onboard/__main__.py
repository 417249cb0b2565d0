"""``python -m asmc_link.onboard``: the controller process."""

import sys

from asmc_link.onboard.controller import main

sys.exit(main())
