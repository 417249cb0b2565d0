"""``python -m asmc_link.bridge``: the bridge process."""

import sys

from asmc_link.bridge.vehicle_bridge import main

sys.exit(main())
