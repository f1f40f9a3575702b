"""How many cases a property test tries: its figure (the count docs/reliability.md quotes, at
APDS_FUZZ_SCALE=1, the default), scaled by APDS_FUZZ_SCALE for a quicker pass (CI runs at a
fraction; a figure is measured at 1)."""

from __future__ import annotations

import os

SCALE = float(os.environ.get('APDS_FUZZ_SCALE', '1'))


def examples(n: int) -> int:
    """Cases per property: ``n`` scaled by APDS_FUZZ_SCALE, at least 1."""
    return max(1, round(n * SCALE))
