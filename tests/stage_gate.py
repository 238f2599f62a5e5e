"""A point inside a DVC stage that a test controls: with ``MASKGD_TEST_GATE=<file>`` set, this
creates ``<file>`` and then waits to be interrupted; without it, it returns at once.

The interrupted-repro test appends it to a stage's command in its copy of the project, so the
interruption lands after the stage's outputs are written and before DVC records them, every time."""

import os
import sys
import time
from pathlib import Path

gate = os.environ.get("MASKGD_TEST_GATE")
if gate:
    Path(gate).touch()
    time.sleep(600)  # the test interrupts long before; a bound so that nothing waits forever
    sys.exit("stage_gate: never interrupted")
