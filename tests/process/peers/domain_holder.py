"""Holds a test domain id (tests/process/domains.py) until its stdin closes, for the domain
id tests: allocations of several processes at once, and a holder that crashes.

usage: domain_holder.py DIRECTORY FIRST LAST [TIMEOUT]
  Leases an id of FIRST..LAST (trying FIRST first, like every other holder, so that they
  contend) with lock files in DIRECTORY, waiting up to TIMEOUT s (default 30), prints
  ``holding ID``, then holds it until stdin reaches its end and prints ``released ID``.
  Exit 0, or 1 with ``timed out: ...`` when no id became free.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from domains import lease_domain  # noqa: E402


def main() -> int:
    directory, first, last = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    timeout = float(sys.argv[4]) if len(sys.argv) > 4 else 30.0
    try:
        lease = lease_domain(range(first, last + 1), directory, timeout=timeout, start=0)
    except TimeoutError as err:
        print(f'timed out: {err}', flush=True)
        return 1
    print(f'holding {lease.domain_id}', flush=True)
    sys.stdin.read()
    lease.release()
    print(f'released {lease.domain_id}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
