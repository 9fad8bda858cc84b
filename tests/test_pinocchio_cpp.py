"""The hand-written Pinocchio C++ laws (bench/pinocchio/) equal the generated C <task>_ctc.

Builds the check program once for both tasks (``pinocchio_baseline.build("check")``: -O1, no
timing code, the wheel's compiled Pinocchio algorithms when it ships them; cached under
bench/build/pinocchio/ by a hash of its inputs, so a rerun does not compile) and runs its
equality check on every C++ variant: the expert baseline (one kinematics pass, fixed-size
Gaussian elimination) and the previous one (second rnea call, Eigen's LU or QR).  No timing is
measured or asserted: speed is bench/pinocchio_baseline.py's.  Skipped when the pin wheel's C++
headers are absent.
"""

import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "bench"))

import pinocchio_baseline as pb  # noqa: E402

pytestmark = pytest.mark.skipif(pb.pinocchio_headers() is None,
                                reason="the pin wheel's Pinocchio C++ headers are not installed")


TASKS = ["ur5_table", "panda_plane"]


@pytest.fixture(scope="module")
def check_program():
    return pb.build("check")


@pytest.mark.parametrize("task", TASKS)
def test_pinocchio_cpp_equals_generated_ctc(task, check_program):
    r = pb.check(task, states=100)
    assert r["task"] == task, r["output"]
    assert r["returncode"] == 0, r["output"]
    assert r["states_checked"] >= 50, r["output"]
    assert r["status_mismatch"] == 0, r["output"]  # every variant returns the generated status
    for v in pb.VARIANTS:
        assert r[f"max_rel_err_{v}"] < pb.TOLERANCE, (v, r["output"])
        assert r[f"allocs_per_call_{v}"] == 0, (v, r["output"])  # fixed-size Eigen, preallocated Data
