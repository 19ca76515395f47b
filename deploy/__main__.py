"""``python -m deploy``: fly an ONNX policy onboard (same as ``mpcgps deploy``)."""

import sys

from deploy.cli import main

sys.exit(main())
