"""experiments/suite_time.py reads a pytest run's durations and counts as pytest prints them."""

from experiments import suite_time

OUTPUT = """\
....F.s                                                              [100%]
============================= slowest durations =============================
12.50s call     tests/test_a.py::test_one[x]
0.50s setup    tests/test_a.py::test_one[x]
3.00s call     tests/test_b.py::test_two
0.01s teardown tests/test_b.py::test_two
FAILED tests/test_b.py::test_three - AssertionError
1 failed, 5 passed, 1 skipped, 3 deselected, 2 warnings in 61.20s (0:01:01)
"""


def test_parse_sums_each_tests_phases_and_reads_the_counts_and_the_files_totals():
    found = suite_time.parse(OUTPUT)
    assert found["seconds"] == {"tests/test_a.py::test_one[x]": 13.0, "tests/test_b.py::test_two": 3.01}
    assert found["counts"] == {"failed": 1, "passed": 5, "skipped": 1, "deselected": 3}
    assert list(found["files"].items()) == [("tests/test_a.py", 13.0), ("tests/test_b.py", 3.01)]
