"""``python -m funnelpilot.replay LOG ...``: the replay command without the ``funnelpilot`` entry point."""

import sys

from funnelpilot.replay.cli import main

sys.exit(main())
