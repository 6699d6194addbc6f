"""Reproduce the paper's §4 example: same code as ``hexajax reproduce``.

python experiments/paper_reproduction.py [--duration 50] [--out DIR] [--force]
"""

import sys

from hexajax.cli import main

if __name__ == "__main__":
    sys.exit(main(["reproduce", *sys.argv[1:]]))
