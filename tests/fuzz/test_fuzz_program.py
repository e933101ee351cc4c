"""The fuzz engine and the ``fuzz`` program: outcomes are classified right, failures are caught,
counts and tables are printed, bad arguments are usage errors."""

from __future__ import annotations

import json
import time

import pytest

from tools import fuzz
from tools.fuzzing import engine, registry


class _Toy(engine.Target):
    name = "toy"
    allowed = (KeyError,)

    def __init__(self, behaviour):
        self.behaviour = behaviour

    def generate(self, rng):
        return rng.randrange(4)

    def run(self, case):
        return self.behaviour(case)


def _refuse_or_accept(case):
    if case == 0:
        raise KeyError("documented")
    return "fine"


def test_engine_classifies_accepts_and_documented_refusals():
    r = engine.run_target(_Toy(_refuse_or_accept), 200, seed=1)
    assert r.inputs == 200 and r.ok()
    assert r.count("accepted") + r.count("refused") == 200
    assert r.count("refused") > 0 and r.count("accepted") > 0


@pytest.mark.parametrize(
    ("behaviour", "kind"),
    [
        (lambda c: 1 / 0 if c == 3 else "fine", "CRASH"),
        (lambda c: (_ for _ in ()).throw(engine.Violation("wrong value")) if c == 2 else "fine", "VIOLATION"),
    ],
)
def test_engine_catches_crashes_and_violations(behaviour, kind):
    r = engine.run_target(_Toy(behaviour), 100, seed=2)
    assert not r.ok()
    assert r.count(kind) > 0
    assert r.failures and r.failures[0].outcome.startswith(kind)
    assert r.failures[0].case  # the failing input is kept for reproduction


def test_engine_stops_a_hang():
    def hang(case):
        if case == 1:
            while True:
                time.sleep(0.01)
        return "fine"

    t0 = time.monotonic()
    r = engine.run_target(_Toy(hang), 20, seed=0, timeout_s=0.2)
    assert r.count("HANG") > 0 and r.inputs == 20
    assert time.monotonic() - t0 < 20 * 0.2 + 5


def test_engine_is_deterministic_for_a_seed():
    a = engine.run_target(registry.select(["can.decode"])["can.decode"](), 300, seed=7)
    b = engine.run_target(registry.select(["can.decode"])["can.decode"](), 300, seed=7)
    assert a.outcomes == b.outcomes


def test_every_parser_family_has_targets():
    names = set(registry.target_classes())
    for family in ("can.", "slcan.", "katana.", "dxl.", "dataset.", "model.", "profile.", "cli."):
        assert any(n.startswith(family) for n in names), family


def test_program_prints_counts_and_outcomes(tmp_path, capsys):
    out = tmp_path / "fuzz.json"
    rc = fuzz.main(["--n", "150", "--targets", "can.decode,slcan.parse", "--json", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "can.decode" in text and "slcan.parse" in text and "inputs" in text and "outcome" in text
    data = json.loads(out.read_text())
    assert [t["inputs"] for t in data["targets"]] == [150, 150]
    assert all(sum(t["outcomes"].values()) == 150 for t in data["targets"])


@pytest.mark.parametrize("argv", [["--n", "0"], ["--targets", "nope"], ["--timeout-s", "-1"], ["--n", "x"]])
def test_program_bad_arguments_are_usage_errors(argv, capsys):
    try:
        rc = fuzz.main(argv)
    except SystemExit as exc:
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err and err[-1].startswith("fuzz")
