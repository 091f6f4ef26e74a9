"""``python -m sb3_psgail.pretrained NAME [NAME ...]``: refresh the shipped zip and card of each driver (a checkout)."""

import sys

from sb3_psgail.pretrained import write_shipped

if __name__ == "__main__":
    for name in sys.argv[1:]:
        print(*write_shipped(name))
