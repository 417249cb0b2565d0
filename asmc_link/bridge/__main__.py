"""``python -m asmc_link.bridge``: the bridge process."""

import sys

from asmc_link.bridge.process import main

sys.exit(main())
