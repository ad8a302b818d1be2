"""``python -m energy_meter`` is the ``energy-meter`` command."""

import sys

from energy_meter.cli import main

sys.exit(main())
