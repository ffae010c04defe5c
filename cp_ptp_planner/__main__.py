"""``python -m cp_ptp_planner``: the offline planner ``cp-ptp-plan`` (:mod:`.cli`)."""

import sys

from cp_ptp_planner.cli import main

sys.exit(main())
