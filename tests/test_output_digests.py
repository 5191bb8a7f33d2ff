"""Every built-in method's outputs on the analytic frames are bit-identical to the recorded ones
(tests/data/output_digests.json, written by ``python tests/output_digests.py --write``).

A refactor must leave them as they are; a change that alters pixels on purpose records the new
digests in the same commit, and its message says why."""

import json

import pytest
from output_digests import RECORD, compute, machine_key


@pytest.fixture(scope="module")
def record():
    records = json.loads(RECORD.read_text())
    if machine_key() not in records:
        pytest.skip(
            f"no output record for this CPU ({machine_key()}; recorded: {', '.join(records)}): "
            f"record one with 'python tests/output_digests.py --write' on a commit known to be right"
        )
    return records[machine_key()]


@pytest.fixture(scope="module")
def digests(record):
    return compute()


def test_every_method_is_recorded(record, digests):
    assert sorted(record) == sorted(digests), "methods added or removed: record them with --write"


def test_outputs_are_bit_identical_to_the_record(record, digests):
    changed = [f"{m}/{f}" for m in digests for f in digests[m] if record.get(m, {}).get(f) != digests[m][f]]
    assert not changed, f"outputs changed: {', '.join(changed)}"
