"""``python -m groundstation``: one MPC flight (same as ``mpcgps fly``)."""

import sys

from groundstation.flycli import main

sys.exit(main())
