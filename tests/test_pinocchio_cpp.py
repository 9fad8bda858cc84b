"""The hand-written Pinocchio C++ law (bench/pinocchio/) equals the generated C <task>_ctc.

Builds the baseline binary of each task (cached under bench/build/pinocchio/) and runs only its
equality check: no timing is asserted.  Skipped when the pin wheel's C++ headers are absent.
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
def built():
    """Build both binaries at once (one g++ per core; each takes about a minute)."""
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(len(TASKS)) as ex:
        return dict(zip(TASKS, ex.map(pb.build, TASKS)))


@pytest.mark.parametrize("task", TASKS)
def test_pinocchio_cpp_equals_generated_ctc(task, built):
    r = pb.run(task, states=100, repeats=1, calls=64)  # timing figures are ignored
    assert r["returncode"] == 0, r["output"]
    assert r["states_checked"] >= 50, r["output"]
    assert r["status_mismatch"] == 0, r["output"]
    assert r["max_rel_err_lu"] < 1e-10, r["output"]
    assert r["max_rel_err_qr"] < 1e-10, r["output"]
    assert r["allocs_per_call_pin"] == 0, r["output"]  # fixed-size Eigen, preallocated Pinocchio Data
