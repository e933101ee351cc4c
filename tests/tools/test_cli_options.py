"""The options every command spells alike: ``--devices NAME|FILE``, ``--instance-seed`` and their old spellings."""

from __future__ import annotations

import argparse

import pytest

from tools import reach_demo
from tools.benchmarks import reach as bench_reach
from tools.benchmarks import sim as bench_sim
from tools.cli_options import add_devices_argument, add_instance_seed_argument


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="cmd")
    add_devices_argument(ap, old=("--profile",))
    add_instance_seed_argument(ap, None, "the robot instance", old=("--seed",))
    return ap


def test_new_spellings_parse_without_a_warning(capsys):
    args = _parser().parse_args(["--devices", "lab.toml", "--instance-seed", "4"])
    assert (args.devices, args.instance_seed) == ("lab.toml", 4)
    assert capsys.readouterr().err == ""


def test_old_spellings_store_into_the_new_options_warn_and_are_hidden(capsys):
    ap = _parser()
    args = ap.parse_args(["--profile", "lab.toml", "--seed", "4"])
    assert (args.devices, args.instance_seed) == ("lab.toml", 4)
    err = capsys.readouterr().err.splitlines()
    assert err == ["cmd: warning: --profile is deprecated, use --devices",
                   "cmd: warning: --seed is deprecated, use --instance-seed"]
    text = ap.format_help()
    assert "--devices NAME|FILE" in text and "--profile" not in text and "--seed" not in text


def test_old_instance_seed_keeps_its_type_check():
    with pytest.raises(SystemExit):
        _parser().parse_args(["--seed", "x"])


@pytest.mark.parametrize("mod", [bench_reach, bench_sim])
def test_benchmarks_take_the_instance_seed_under_both_spellings(mod, capsys):
    ap = argparse.ArgumentParser(prog="bench")
    mod.add_arguments(ap)
    assert ap.parse_args(["--instance-seed", "3"]).instance_seed == 3
    assert ap.parse_args(["--seed", "3"]).instance_seed == 3
    assert "deprecated" in capsys.readouterr().err


def test_reach_demo_seed_draws_placements_and_the_instance_is_its_own_option(tmp_path, capsys):
    ap = reach_demo.build_parser()
    args = ap.parse_args(["--instance-seed", "2", "--model", "m.json", "--out", str(tmp_path)])
    args.model = None
    args.localiser = "geometric-nominal"
    reach_demo.check_args(args)
    assert (args.instance_seed, args.seed) == (2, 2)  # placements follow the instance by default
    args = ap.parse_args(["--seed", "5", "--localiser", "geometric-nominal", "--out", str(tmp_path)])
    reach_demo.check_args(args)
    assert (args.instance_seed, args.seed) == (0, 5)
    assert "--seed seeds the placements only" in capsys.readouterr().err
