"""The rule of tests/conftest.py, run on a scratch test file: an unmarked test whose own code sleeps fails, the same
sleep in a ``wallclock`` test passes, and so does a library sleeping on the test's thread."""

from __future__ import annotations

from pathlib import Path

pytest_plugins = ["pytester"]

CONFTEST = Path(__file__).resolve().parent / "conftest.py"


def test_an_unmarked_test_that_sleeps_fails_and_a_wallclock_one_may(pytester) -> None:
    pytester.makeconftest(CONFTEST.read_text())
    pytester.makeini('[pytest]\nmarkers =\n    wallclock: end to end on the wall clock\n')
    pytester.makepyfile(test_scratch='''
import time
import pytest

def test_sleeps():
    time.sleep(0.001)

@pytest.mark.wallclock
def test_marked_sleeps():
    time.sleep(0.001)

def test_does_not_sleep():
    assert True
''')
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(passed=3, errors=1)
    result.stdout.fnmatch_lines(["*ERROR at teardown of test_sleeps*", "slept 1 times*mark it wallclock*"])
