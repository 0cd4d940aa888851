"""Drive the biped: the front door of ``leakyrnn-walk`` in a checkout.

    python walk.py --help           # the same as leakyrnn-walk --help (thesis/commands/walk.py)
"""

import sys

from thesis.commands.walk import main

if __name__ == "__main__":
    sys.exit(main())
