"""A short soak: a few simulated minutes of collection with every emulator fault on, one SIGKILL in
the middle and a resume. What must hold (the long run, ``soak --samples 2000``, checks the same):

* no stored sample has a target more than 2 mm from the world's truth, every stored sample is scored;
* no contact between the robots (true geometry);
* the dataset survives the kill: it loads, holds no duplicate sample, and the resumed collection
  reaches the number of samples asked for;
* the faults were really injected, and the drivers saw them (errors counted, requests retried).
"""

from __future__ import annotations

import json

import pytest

from tools import soak

SAMPLES = 24


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("soak")
    rc = soak.main(["--samples", str(SAMPLES), "--kill-after-samples", "10", "--kill-every-s", "0", "--out", str(out),
                    "--max-wall-s", "240", "--quiet"])
    result = json.loads((out / "soak.json").read_text())
    result["rc"] = rc
    return result


def test_stored_targets_match_the_truth_and_robots_never_touch(report):
    assert report["samples_stored"] > 0
    assert report["unscored_samples"] <= report["kills"]  # at most the sample in flight per kill
    assert report["targets_over_2mm"] == 0, report["max_target_error_mm"]
    assert report["true_contacts"] == 0


def test_killed_collection_resumes_into_a_valid_dataset(report):
    assert report["kills"] >= 1 and report["resumes"] >= 1
    assert not [p for p in report["problems"] if not p.startswith("run ")], report["problems"]  # valid, no duplicates


def test_faults_were_injected_and_detected(report):
    injected = report["faults_injected"]
    assert injected["joints.head"]["frames_lost"] > 0
    assert injected["placer"]["corrupted_bytes"] > 0
    assert injected["cameras.left"]["dropped_fault"] + injected["cameras.right"]["dropped_fault"] > 0
    detected = report["faults_detected_by_drivers"]
    assert detected["placer"]["crc_errors"] > 0 or detected["placer"]["timeouts"] > 0
    assert sum(sum(v.values()) for v in report["retries"].values()) > 0


def test_collection_completes_without_an_error(report):
    assert report["complete"] and report["samples_stored"] == SAMPLES
    assert not report["problems"], report["problems"]
    assert report["rc"] == 0
