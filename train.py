"""Train leaky-integrator networks: the front door of ``leakyrnn-train`` in a checkout.

    python train.py --help          # the same as leakyrnn-train --help (leakyrnn/commands/train.py)
"""

import sys

from leakyrnn.commands.train import main

if __name__ == "__main__":
    sys.exit(main())
