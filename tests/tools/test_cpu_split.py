"""The benchmarks' CPU split: a part's CPU is counted, and every wrapped function is restored after."""

from __future__ import annotations

import sys
import types

from tools.benchmarks.cpu_split import CpuSplit


class _Base:
    def work(self) -> int:
        return sum(range(20_000))


class _Child(_Base):
    pass


def test_inherited_and_own_methods_are_counted_and_restored(monkeypatch):
    mod = types.ModuleType("cpu_split_fixture")
    mod.Base, mod.Child = _Base, _Child
    monkeypatch.setitem(sys.modules, "cpu_split_fixture", mod)
    split = CpuSplit([("child", "cpu_split_fixture:Child.work"), ("base", "cpu_split_fixture:Base.work")])
    with split:
        _Child().work()
        _Base().work()
        _Base().work()
    assert split.calls["child"] == 1 and split.calls["base"] == 2
    assert "work" not in _Child.__dict__  # inherited again, not a copy left on the subclass
    assert _Base.__dict__["work"] is _Base.work and _Base().work() == sum(range(20_000))


def test_every_part_of_the_collection_bench_names_a_function_that_exists():
    import importlib
    import inspect

    from tools.benchmarks.collect import CPU_PARTS

    missing = []
    for part, target in CPU_PARTS:
        mod_name, _, qual = target.partition(":")
        try:
            owner = importlib.import_module(mod_name)
        except ImportError:  # an optional extra (the viewer) that is not installed
            continue
        *path, attr = qual.split(".")
        for name in path:
            owner = getattr(owner, name)
        try:
            inspect.getattr_static(owner, attr)
        except AttributeError:
            missing.append(f"{part}: {target}")
    assert not missing, "CPU split targets that no longer exist: " + ", ".join(missing)
