"""``python -m sitl``: the same as ``quadpilot sitl``."""

import sys

from quadpilot.cli import main

sys.exit(main(["sitl", *sys.argv[1:]]))
