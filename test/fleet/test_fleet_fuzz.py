"""Issue 16's traffic target, fuzzed: random fleets (2 to 5 vehicles) on random workloads
(up to 8 packages, random houses, delivery times and arrivals): no two vehicles ever closer
than the safety distance, no stall, every package delivered once, by one vehicle. Fixed-seed
(kit/fuzz.py); the offline composition is the lockstep system's (test_fleet_ros.py)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from kit import fuzz

from apds_ros2.system.composition import Composition, OfflineOptions

pytestmark = [pytest.mark.fuzz, pytest.mark.system]

REQUEST = st.fixed_dictionaries({
    'at': st.integers(0, 120), 'house': st.integers(1, 3),
    'delivery_time': st.integers(0, 8), 'deadline': st.integers(100, 2000)})


@settings(max_examples=fuzz.examples(6), deadline=None)
@given(vehicles=st.integers(2, 5), requests=st.lists(REQUEST, min_size=1, max_size=8))
def test_a_random_fleet_keeps_its_distance_and_delivers_everything(vehicles, requests):
    scenario = {'name': 'fuzz', 'algorithm': 'EDF', 'end': {'all_delivered': True,
                                                             'max_time': 3000},
                'requests': requests}
    r = Composition(OfflineOptions(scenario=scenario, vehicles=vehicles)).run()
    fuzz.note(vehicles=vehicles, packages=len(requests), min_separation=r['min_separation'])
    assert r['safety_violations'] == 0, r['min_separation']
    assert r['stalls'] == 0 and r['end']['reason'] == 'all delivered'
    picked = [e['package_id'] for e in r['events'] if e['kind'] == 'picked_up']
    assert sorted(picked) == sorted(p['id'] for p in r['packages'])
    assert all(p['vehicle'] in range(1, vehicles + 1) for p in r['packages'])
