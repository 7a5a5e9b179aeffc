"""Fuzz campaign on the C API of the three product FMUs (see fmi_fuzz.py): random call sequences in child
processes; every call returns a status, no process dies or hangs, no output is NaN, every instance recovers.

The CI size is bounded (``SEQUENCES`` per FMU, fixed seed); ``benchmarks/fuzz_fmus.py`` runs longer campaigns.
"""
from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor

import pytest

import fmi_fuzz
from conftest import FUZZ_SCALE

#: Sequences per FMU in CI (three FMUs: 1,200 sequences, about 40 calls each).
SEQUENCES = 400 * FUZZ_SCALE
SEED = 20261216


@pytest.fixture(scope="module")
def campaign(fmu_dirs) -> dict:
    """The campaign on the three FMUs, two at a time (one child process each)."""
    def one(item):
        name, folder = item
        info = fmi_fuzz.model_info(folder)
        return name, fmi_fuzz.run_batches(folder, fmi_fuzz.sequences(info, SEQUENCES, SEED), batch=100)

    with ThreadPoolExecutor(max_workers=2) as pool:
        report = dict(pool.map(one, sorted(fmu_dirs.items())))
    print(json.dumps({name: {k: v for k, v in r.items() if k not in ("problems", "crashes")} | {
        "problems": len(r["problems"]), "crashes": len(r["crashes"])} for name, r in report.items()}, indent=1))
    return report


@pytest.mark.parametrize("name", ["UnicycleController", "UnicyclePlant", "UnicycleReference"])
def test_no_call_sequence_crashes_hangs_or_breaks_an_instance(campaign, name):
    r = campaign[name]
    assert r["crashes"] == [], r["crashes"][:1]
    assert r["problems"] == [], r["problems"][:5]
    assert r["sequences"] == SEQUENCES
    # the campaign reached the interesting answers: errors for hostile calls and successes for valid ones
    assert r["statuses"].get("0", 0) > 2000 and r["statuses"].get("3", 0) > 1000, r["statuses"]
    assert r["calls"] > 10 * SEQUENCES


def test_a_crashing_sequence_is_found_and_named(tmp_path, fmu_dirs):
    """The harness itself: a sequence that kills its child (here: a call through a NULL function pointer made
    by a monkeypatched op) is replayed alone and named, while the rest of its batch still reports."""
    folder = fmu_dirs["UnicyclePlant"]
    info = fmi_fuzz.model_info(folder)
    calls = fmi_fuzz.sequences(info, 5, SEED, length=5)
    calls[2] = calls[2][:1] + [["crash_for_test"]]
    r = fmi_fuzz.run_batches(folder, calls, batch=5)
    assert [c["sequence"] for c in r["crashes"]] == [2]
    assert r["crashes"][0]["how"].startswith("crash -11")
    assert r["sequences"] == 4
