"""tests/conftest.py's ``balance``: the order it gives xdist's worksteal is a permutation of the collection, keeps
each long block together, deals the long work evenly and gives every worker the same number of tests."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

from conftest import LONG_TESTS, _long_key, balance
from hypothesis import given, settings
from hypothesis import strategies as st


@dataclass(frozen=True)
class FakeItem:
    nodeid: str


LONG = [FakeItem(p if "::" in p else f"{p}::test_{k}") for p in LONG_TESTS for k in range(2 if "::" not in p else 1)]


@settings(max_examples=50, deadline=None)
@given(light=st.integers(0, 400), workers=st.integers(2, 5), seed=st.randoms(use_true_random=False))
def test_balance_is_a_permutation_with_equal_shares_and_whole_blocks(light, workers, seed):
    items = LONG + [FakeItem(f"tests/core/test_light.py::test_{k}") for k in range(light)]
    seed.shuffle(items)
    out = balance(items, workers)
    assert sorted(i.nodeid for i in out) == sorted(i.nodeid for i in items)
    quota = len(items) // workers
    if light >= workers * len(LONG):  # enough light tests to fill every share past its long tests
        starts = [0]
        for w in range(workers):
            starts.append(starts[-1] + quota + (1 if w < len(items) % workers else 0))
        shares = [out[a:b] for a, b in itertools.pairwise(starts)]
        loads = [sum(LONG_TESTS[k] for k in {_long_key(i) for i in share} - {None}) for share in shares]
        assert max(loads) - min(loads) <= max(LONG_TESTS.values())  # LPT: within one block of even
    for key in {_long_key(i) for i in items} - {None}:
        where = [n for n, i in enumerate(out) if _long_key(i) == key]
        assert where == list(range(where[0], where[0] + len(where))), key  # one block, one worker
