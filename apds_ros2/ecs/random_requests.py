"""The Add to Q button's packages: a seeded stream, so that a run with the button pressed is
repeatable. Pure."""

from __future__ import annotations

import random
from collections.abc import Iterable

# The ranges (integers, like Table 1's numbers).
RANDOM_DELIVERY_TIME_S = (1, 6)
RANDOM_SLACK_S = (100, 1500)     # deadline = arrival + slack


class RandomRequests:
    """The Add to Q button: a seeded stream of random packages.

    House uniform among the track's houses; delivery_time a uniform integer 1..6 s; deadline =
    arrival + a uniform integer 100..1500 s. ``draw()`` returns (house, delivery_time, slack).
    """

    def __init__(self, houses: Iterable[int], seed: int) -> None:
        self._houses = sorted(houses)
        if not self._houses:
            raise ValueError('the track has no houses to send packages to')
        self._rng = random.Random(seed)

    def draw(self) -> tuple[int, float, float]:
        house = self._rng.choice(self._houses)
        delivery_time = float(self._rng.randint(*RANDOM_DELIVERY_TIME_S))
        slack = float(self._rng.randint(*RANDOM_SLACK_S))
        return house, delivery_time, slack
