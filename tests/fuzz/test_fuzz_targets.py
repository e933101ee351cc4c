"""Every fuzz target at CI size: only documented errors, no crash, no hang, no wrong value.

The long run is ``fuzz --n 100000``; here each target gets a few hundred to a few thousand
inputs (the whole file stays well under a minute). Defects already reported are counted as
``known`` (see ``tools/fuzzing/known.py`` and ``test_known_issues.py``) and do not fail these tests;
anything new does, with the failing input in the message.
"""

from __future__ import annotations

import pytest
from fuzz_helpers import explain, run_ci

from tools.fuzzing import cli, files, known, model_files, wire_can, wire_dynamixel, wire_katana

# (target, inputs at CI size)
WIRE = [
    (wire_can.CanDecode, 3000),
    (wire_can.CanEncode, 3000),
    (wire_can.CanBoards, 800),
    (wire_can.SlcanParse, 3000),
    (wire_can.SlcanAdapterLines, 2000),
    (wire_can.SlcanHost, 1500),
    (wire_katana.KatanaReply, 3000),
    (wire_katana.KatanaRequest, 2000),
    (wire_katana.KatanaDriver, 1200),
    (wire_dynamixel.DxlStatus, 3000),
    (wire_dynamixel.DxlInstruction, 2000),
    (wire_dynamixel.DxlStream, 1500),
    (wire_dynamixel.DxlDriver, 800),
]
FILES = [
    (files.DatasetFolder, 300),
    (files.DatasetOriginal, 300),
    (model_files.ModelBytes, 250),
    (model_files.ModelStructure, 250),
    (files.ProfileToml, 250),
]


def _check(r, n, expect_accepted=True, expect_refused=True):
    assert r.setup_error is None, explain(r)
    assert r.inputs == n, explain(r)
    assert r.n_failures == 0, explain(r)
    if expect_accepted:
        assert r.count("accepted") > 0, explain(r)  # the generator reaches the parser's good paths
    if expect_refused:
        assert r.count("refused") > 0, explain(r)  # ... and its error paths
    for issue_id in r.known:
        assert known.by_id(issue_id).targets, issue_id


@pytest.mark.parametrize(("cls", "n"), WIRE, ids=[c.name for c, _ in WIRE])
def test_wire_target(cls, n):
    r = run_ci(cls, n)
    # a device emulator must answer everything: it has no documented refusal
    _check(r, n, expect_refused=bool(cls.allowed))


@pytest.mark.parametrize(("cls", "n"), FILES, ids=[c.name for c, _ in FILES])
def test_file_target(cls, n):
    _check(run_ci(cls, n), n)


def test_single_bit_flips_of_a_model_file_are_all_refused_or_harmless():
    """A model file with one flipped bit is refused (by its fingerprint or as broken JSON), or the flip
    left the parsed document identical; it never loads as a different model."""

    class OneBit(model_files.ModelBytes):
        name = "model.one-bit"

        def generate(self, rng):
            from tools.fuzzing import mutate

            data, note = mutate.bit_flips(self.base, rng, k=1)
            return data, note

    r = run_ci(OneBit, 400)
    _check(r, 400, expect_accepted=False)
    assert r.count("refused") >= 390, explain(r)


CLI_DEEP = {"train-localiser": 1, "evaluate-localiser": 1, "fuzz": 1}
CLI = [c for c in cli.TARGETS]


@pytest.mark.parametrize("cls", CLI, ids=[c.name for c in CLI])
def test_cli_target(cls):
    try:
        __import__(cls.__dict__.get("_module", "") or _module_of(cls))
    except ModuleNotFoundError as exc:
        pytest.skip(f"{cls.spec_name} is not installed here ({exc.name})")
    r = run_ci(cls, 120, timeout_s=120.0, deep_runs=CLI_DEEP.get(cls.spec_name, 0))
    _check(r, 120)


def _module_of(cls) -> str:
    import tempfile
    from pathlib import Path

    return next(s.module for s in cli._tools(Path(tempfile.gettempdir())) if s.prog == cls.spec_name)
