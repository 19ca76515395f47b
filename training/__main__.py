"""``python -m training``: the same as ``mpcgps train``."""

import sys

from training.traincli import main

sys.exit(main())
