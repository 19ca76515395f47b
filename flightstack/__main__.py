"""``python -m flightstack``: the SITL vehicle process (same as ``mpcgps sitl``)."""

import sys

from flightstack.sitlcli import main

sys.exit(main())
