"""``python -m softarm.ik OUT.png``: the statically reachable envelope of the default arm."""
from __future__ import annotations

import argparse
import sys
from typing import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    """Draw :func:`softarm.figures.envelope_figure` into ``OUT.png``."""
    from softarm.figures import envelope_figure

    ap = argparse.ArgumentParser(prog='python -m softarm.ik',
                                 description='Plot the statically reachable envelope.')
    ap.add_argument('out', help='PNG path')
    a = ap.parse_args(argv)
    envelope_figure(a.out)
    return 0


if __name__ == '__main__':
    sys.exit(main())
