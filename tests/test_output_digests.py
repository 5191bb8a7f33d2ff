"""Every built-in method's outputs on the analytic frames are bit-identical to the recorded ones
(tests/data/output_digests.json, written by ``python tests/output_digests.py --write``).

A refactor must leave them as they are; a change that alters pixels on purpose records the new
digests in the same commit, and its message says why."""

import json

import pytest
from output_digests import RECORD, compute


@pytest.fixture(scope="module")
def digests():
    return compute()


def test_every_method_is_recorded(digests):
    record = json.loads(RECORD.read_text())
    assert sorted(record) == sorted(digests), "methods added or removed: record them with --write"


def test_outputs_are_bit_identical_to_the_record(digests):
    record = json.loads(RECORD.read_text())
    changed = [f"{m}/{f}" for m in digests for f in digests[m] if record.get(m, {}).get(f) != digests[m][f]]
    assert not changed, f"outputs changed: {', '.join(changed)}"
