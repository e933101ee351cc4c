"""Fuzz targets on the command lines: mutated argv for every tool.

More in ``docs/modules.md`` (section ``tools.fuzzing.cli``).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import os
import random
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from tools.fuzzing import mutate
from tools.fuzzing.engine import Target, Violation

ROOT = Path(__file__).resolve().parents[2]


class _Parsed(BaseException):
    """Raised from the intercepted ``parse_args`` once the tool's arguments parsed."""

    def __init__(self, namespace: argparse.Namespace) -> None:
        super().__init__()
        self.namespace = namespace


class CliTraceback(Violation):
    """A tool ended with a Python traceback instead of a usage error or a one-line message."""


@dataclass
class ToolSpec:
    prog: str
    module: str
    base: list[list[str]]  # valid commands ({tmp} is the scratch folder)
    deep_timeout_s: float = 20.0
    heavy: bool = False  # a whole run opens a simulated workcell or renders: fewer whole runs


def _tools(tmp: Path) -> list[ToolSpec]:
    d = str(tmp)
    return [
        ToolSpec("train-localiser", "tools.train_localiser",
                 [[f"{d}/data", "--out", f"{d}/train", "--recipe", "paper", "--epochs", "1", "--no-report"],
                  [f"{d}/data", "--out", f"{d}/train", "--split", "rp", "--runs", "1", "--epochs", "2",
                   "--seeds", "1,2", "--no-report", "--reach-centre", "0.3,0.0,-0.5"]]),
        ToolSpec("evaluate-localiser", "tools.evaluate_localiser",
                 [[f"{d}/model.json", f"{d}/data", "--out", f"{d}/eval", "--no-report"],
                  [f"{d}/model.json", f"{d}/data", "--out", f"{d}/eval", "--subset", "test"]]),
        ToolSpec("sim-dataset", "tools.sim_dataset",
                 [["--samples", "2", "--rps", "1", "--out", f"{d}/sim", "--quiet", "--renderer", "tiny"],
                  ["--samples", "3", "--out", f"{d}/sim", "--quiet", "--workspace", "-0.5", "-0.2", "-0.05", "-0.3",
                   "0.1", "0.1", "--torso-pitch", "0", "5"]], deep_timeout_s=60.0, heavy=True),
        ToolSpec("collect-rp", "tools.collect_rp",
                 [["--devices", "sim", "--samples", "2", "--out", f"{d}/collect", "--quiet"],
                  ["--devices", "sim", "--samples", "3", "--rps", "1", "--out", f"{d}/collect", "--faults",
                   "--quiet", "--seed", "2"]], deep_timeout_s=60.0, heavy=True),
        ToolSpec("reach-demo", "tools.reach_demo", [["--trials", "1", "--out", f"{d}/reach"]], deep_timeout_s=90.0,
                 heavy=True),
        ToolSpec("bench", "tools.bench",
                 [["drivers", "--quick", "--out", f"{d}/bench"], ["all", "--quick", "--out", f"{d}/bench"]],
                 deep_timeout_s=30.0, heavy=True),
        ToolSpec("fuzz", "tools.fuzz", [["--n", "5", "--targets", "can.decode"]]),
        ToolSpec("soak", "tools.soak", [["--samples", "3", "--kill-every-s", "0", "--max-runs", "1", "--out",
                                         f"{d}/soak", "--quiet"]], deep_timeout_s=90.0, heavy=True),
    ]


def _odd_values(tmp: Path) -> tuple[str, ...]:
    return (
        "nan", "inf", "-inf", "-1", "0", "1e9", "99999999999999999999", "1.5", "", " ", "-", "--", "x", "1,2,3",
        "1,,2", "nan,nan,nan", "a,b,c", "é", "\udcff", "9" * 400, str(tmp / "missing"), str(tmp / "garbage.bin"),
        str(tmp / "emptydir"), "/dev/null", "/", str(tmp / "data"), str(tmp / "model.json"), str(tmp / "ro/out"),
        "--help", "-h",
    )


def _prepare(tmp: Path) -> None:
    """Tiny valid inputs for the base commands, and a few odd files."""
    from tools.fuzzing.files import _small_dataset_folder
    from tools.fuzzing.model_files import _model_bytes

    _small_dataset_folder(tmp / "data", n=40)
    (tmp / "model.json").write_bytes(_model_bytes())
    (tmp / "garbage.bin").write_bytes(os.urandom(256))
    (tmp / "emptydir").mkdir(exist_ok=True)
    ro = tmp / "ro"
    ro.mkdir(exist_ok=True)
    ro.chmod(0o500)


class CliTarget(Target):
    group = "cli"
    allowed = ()
    spec_name = ""
    deep_runs = 25  # whole runs of a light tool (the program's default; tests lower it)
    heavy_deep_runs = 4  # whole runs of a heavy one

    def __init__(self) -> None:
        self.tmp = Path(tempfile.mkdtemp(prefix=f"fuzz-{self.spec_name}-"))
        _prepare(self.tmp)
        self.spec = next(s for s in _tools(self.tmp) if s.prog == self.spec_name)
        self.min_timeout_s = self.spec.deep_timeout_s + 30.0  # a whole run is bounded by its own limit
        self.module = importlib.import_module(self.spec.module)
        self.options = self._option_strings()
        self.odd = _odd_values(self.tmp)
        self._deep_left = min(self.deep_runs, self.heavy_deep_runs) if self.spec.heavy else self.deep_runs
        self._pick = random.Random(f"deep/{self.spec_name}")
        self._memo: dict[tuple[str, ...], str] = {}

    def _option_strings(self) -> list[str]:
        build = getattr(self.module, "build_parser", None)
        if build is None:
            return ["--out", "--quick", "--seed", "--help"]
        return [o for a in build()._actions for o in a.option_strings]

    def generate(self, rng: random.Random) -> list[str]:
        argv = list(rng.choice(self.spec.base))
        for _ in range(rng.choice((0, 1, 1, 2, 3))):
            op = rng.random()
            if op < 0.4 and argv:
                i = rng.randrange(len(argv))
                argv[i] = rng.choice(self.odd)
            elif op < 0.55 and argv:
                del argv[rng.randrange(len(argv))]
            elif op < 0.65:
                opt = rng.choice(self.options)
                argv.insert(rng.randrange(len(argv) + 1), opt)
                if rng.random() < 0.7:
                    argv.insert(argv.index(opt) + 1, rng.choice(self.odd))
            elif op < 0.72:
                argv.insert(rng.randrange(len(argv) + 1), rng.choice(("--bogus", "-z", "--out=", "--seed=1=2",
                                                                       "--", "-", "extra")))
            elif op < 0.8 and len(argv) > 1:
                i = rng.randrange(len(argv) - 1)
                argv[i], argv[i + 1] = argv[i + 1], argv[i]
            elif op < 0.88 and argv:
                i = rng.randrange(len(argv))
                if argv[i].startswith("--") and len(argv[i]) > 4:
                    argv[i] = argv[i][: rng.randrange(3, len(argv[i]))]  # an abbreviation, maybe ambiguous
            elif argv:
                i = rng.randrange(len(argv))
                argv.insert(i, argv[i])
        if rng.random() < 0.05:
            argv = [mutate.mutate_bytes(a.encode("utf-8", "surrogateescape"), rng)[0].decode("utf-8",
                                                                                               "surrogateescape")
                    for a in argv]
        return argv

    # ------------------------------------------------------------------ level 1: the parser

    def _parse(self, argv: list[str]) -> tuple[str, str]:
        """('usage', stderr) | ('help', '') | ('parsed', '') from the tool's own parser, in process."""
        original = argparse.ArgumentParser.parse_args

        def intercept(parser, args=None, namespace=None):
            ns = original(parser, args, namespace)
            raise _Parsed(ns)

        err = io.StringIO()
        argparse.ArgumentParser.parse_args = intercept  # type: ignore[method-assign]
        try:
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                self.module.main(list(argv))
        except _Parsed:
            return "parsed", ""
        except SystemExit as exc:
            code = exc.code
            if code == 0:
                return "help", ""
            if code == 2:
                return "usage", err.getvalue()
            raise Violation(f"the parser exited with status {code!r}: {err.getvalue().strip()[-200:]}") from None
        finally:
            argparse.ArgumentParser.parse_args = original  # type: ignore[method-assign]
        raise Violation("main() returned without parsing its arguments")

    # ------------------------------------------------------------------ level 2: the whole tool

    def _deep(self, argv: list[str]) -> str:
        key = tuple(argv)
        if key in self._memo:
            return self._memo[key]
        for sub in ("train", "eval", "sim", "collect", "reach", "bench", "soak"):
            shutil.rmtree(self.tmp / sub, ignore_errors=True)
        env = {**os.environ, "PYTHONPATH": str(ROOT), "LOGLEVEL": "ERROR", "PYTHONWARNINGS": "ignore"}
        cmd = [sys.executable, "-m", self.spec.module, *argv]
        try:
            proc = subprocess.run(cmd, cwd=self.tmp, env=env, capture_output=True, timeout=self.spec.deep_timeout_s,
                                  errors="surrogateescape")
        except subprocess.TimeoutExpired:
            self._memo[key] = "ran past the time limit (valid input, real work)"
            return self._memo[key]
        err = proc.stderr
        if "Traceback (most recent call last)" in err:
            tail = "\n".join(err.strip().splitlines()[-4:])
            raise CliTraceback(f"{self.spec.prog} {argv!r} ended with a traceback:\n{tail}")
        lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith(("INFO", "WARNING", "DEBUG"))
                 and "\r" not in ln]
        if proc.returncode == 0:
            label = "ran to the end (exit 0)"
        elif proc.returncode == 2 and lines and (lines[0].startswith("usage:") or lines[-1].startswith(
                f"{self.spec.prog}:")):
            if len([ln for ln in lines if ln.startswith(f"{self.spec.prog}:")]) != 1:
                raise Violation(f"{argv!r}: exit 2 with {len(lines)} lines on stderr: {lines[-3:]}")
            label = "one-line error (exit 2)"
        elif proc.returncode < 0:
            raise Violation(f"{argv!r}: killed by signal {-proc.returncode}")
        else:
            msg = [ln for ln in lines if ln.startswith(f"{self.spec.prog}:")]
            if len(msg) != 1:
                raise Violation(f"{argv!r}: exit {proc.returncode} with stderr {lines[-4:]!r}")
            label = f"one-line error (exit {proc.returncode})"
        self._memo[key] = label
        return label

    def run(self, argv: list[str]) -> str:
        kind, _ = self._parse(argv)
        if kind == "usage":
            raise _usage_error()
        if kind == "help":
            return "help printed (exit 0)"
        if self._deep_left > 0 and self._pick.random() < 0.5:
            self._deep_left -= 1
            return "parsed, then " + self._deep(argv)
        return "parsed (not run)"

    def close(self) -> None:
        (self.tmp / "ro").chmod(0o700)
        shutil.rmtree(self.tmp, ignore_errors=True)


class UsageError(Exception):
    """argparse refused the command line (exit status 2 with its usage message)."""


def _usage_error() -> UsageError:
    return UsageError("usage error")


def _make(prog: str) -> type[CliTarget]:
    cls = type(f"Cli_{prog.replace('-', '_')}", (CliTarget,), {
        "name": f"cli.{prog}",
        "description": f"mutated argv of {prog}",
        "spec_name": prog,
        "allowed": (UsageError,),
    })
    return cls


TARGETS = tuple(_make(p) for p in ("train-localiser", "evaluate-localiser", "sim-dataset", "collect-rp", "reach-demo",
                                   "bench", "fuzz", "soak"))
