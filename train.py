"""Train leaky-integrator networks: the front door of ``leakyrnn-train`` in a checkout.

    python train.py --help          # the same as leakyrnn-train --help (thesis/commands/train.py)
"""

import signal
import sys

if __name__ == "__main__":
    try:
        from thesis.commands.train import main
    except KeyboardInterrupt:  # Ctrl-C while the libraries load
        print("train.py: interrupted before training began; nothing to resume", file=sys.stderr)
        sys.exit(130)
    status = main()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the work is done: a late Ctrl-C changes nothing
    sys.exit(status)
