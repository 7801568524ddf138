import sys

from quadpilot.cli import main

sys.exit(main())
