"""Every built-in method's outputs on the analytic frames are bit-identical to the recorded ones
(tests/data/output_digests.json, written by ``python tests/output_digests.py --write``), for every
generic LLVM target this CPU can run: ``x86-64-v3`` (AVX2) everywhere, ``x86-64-v4`` (AVX-512) too
on an AVX-512 machine. Neither is skipped where its CPU runs it.

A refactor must leave them as they are; a change that alters pixels on purpose records the new
digests in the same commit, and its message says why."""

import json

import pytest
from output_digests import RECORD, compute

from harness.frames.backend import LLVM_TARGETS, runnable_llvm_targets

RECORDS = json.loads(RECORD.read_text())


def test_every_target_is_recorded():
    assert sorted(RECORDS) == sorted(LLVM_TARGETS), f"record every target of LLVM_TARGETS: {sorted(RECORDS)}"


def test_an_x86_64_machine_runs_the_avx2_record():
    """The AVX2 level is what every CI machine of this project runs: it is never left out there."""
    import platform

    if platform.machine() == "x86_64":
        assert "x86-64-v3" in runnable_llvm_targets()


@pytest.mark.parametrize("target", runnable_llvm_targets())
def test_outputs_are_bit_identical_to_the_record(target):
    record, digests = RECORDS[target], compute(target)
    assert sorted(record) == sorted(digests), "methods added or removed: record them with --write"
    changed = [f"{m}/{f}" for m in digests for f in digests[m] if record.get(m, {}).get(f) != digests[m][f]]
    assert not changed, f"outputs changed on {target}: {', '.join(changed)}"
