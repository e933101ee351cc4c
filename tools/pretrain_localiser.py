"""``pretrain-localiser``: one localiser trained on the samples of many robots, to adapt to a new one.

    pretrain-localiser DATA... --out MODEL                 # dataset folders (or CSVs), one robot each
    pretrain-localiser --sim-instances 20 --out MODEL      # simulated robots drawn in-process
    train-localiser DATA --init MODEL --out DIR            # adapt it to a robot (``adapt_command``)

The simulated robots are drawn from the instance perturbation distribution (seeds from
``--instance-seed0``); their samples come from the projected sampler (``bench peers``), labelled as
a workcell labels them: the placer's encoders through the nominal placer and the registered base.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from calibrationless.dataset import Dataset, DatasetError, load_dataset
from calibrationless.modelfile import ModelFileError
from drivers import description as desc
from sim_devices.instance import RobotInstance
from tools.logsetup import init_logging
from tools.sampling import placer_command, placer_label

log = logging.getLogger("pretrain-localiser")

PRETRAIN_SEED0 = 100_000  # pretraining robots' instance seeds start here (the benchmarks' test robots lie below)


# --------------------------------------------------------------------------------------------------
# simulated robots, labelled as a workcell labels them


def block_position_root(instance: RobotInstance, label_root: np.ndarray) -> np.ndarray:
    """Where the block truly is (root frame) when the placer is sent to ``label_root`` through the
    nominal placer and the registered (nominal) base: the true base, links, encoder zeros, seat."""
    reg = instance.nominal_placer_base()
    motors = placer_command(reg, label_root)
    block = desc.katana_block_pose(instance.true_katana_geometry(), motors) @ instance.block_seat()
    return (instance.true_placer_base() @ block)[:3, 3]


def workcell_label(instance: RobotInstance, block_root: np.ndarray, iterations: int = 8) -> np.ndarray | None:
    """The label a workcell stores for a block truly at ``block_root``: the commanded point whose true
    placement lands there (found by fixed-point iteration), read back through the nominal placer
    model and the registration. None when the placer cannot reach it."""
    reg = instance.nominal_placer_base()
    target = np.asarray(block_root, dtype=float)
    aim = target.copy()
    try:
        for _ in range(iterations):
            miss = target - block_position_root(instance, aim)
            aim = aim + miss
            if np.linalg.norm(miss) < 1e-9:
                break
        return placer_label(reg, placer_command(reg, aim))[1]
    except desc.UnreachableError:
        return None


def simulated_robot(instance: RobotInstance, samples: int, rps: int, seed: int) -> tuple[Dataset, np.ndarray]:
    """(dataset with workcell labels, true block positions) of one simulated robot from the projected
    sampler of ``bench peers`` (images from the block's true position; labels from the placer)."""
    from tools.benchmarks.peers import projected_dataset

    ds = projected_dataset(instance, samples, rps, seed)
    truth = ds.targets_m
    labels = np.full_like(truth, np.nan)
    for r in np.unique(ds.rp_id):
        rows = ds.rp_id == r
        lab = workcell_label(instance, truth[rows][0])
        if lab is not None:
            labels[rows] = lab
    keep = np.flatnonzero(np.all(np.isfinite(labels), axis=1))
    out = ds.subset(keep)
    out.targets_m = labels[keep]
    out.meta = {**ds.meta, "label_frame": "root", "label_from": "placer encoders, nominal placer, nominal base",
                "instance_seed": instance.seed}
    return out, truth[keep]


def pretraining_instances(n: int, seed0: int = PRETRAIN_SEED0, exclude: Sequence[int] = ()) -> list[RobotInstance]:
    """``n`` robots drawn from the perturbation distribution, none with a seed in ``exclude``."""
    seeds = [s for s in range(seed0, seed0 + n + len(exclude)) if s not in set(exclude)][:n]
    return [RobotInstance.sample(s) for s in seeds]


def simulated_pretraining_data(n_instances: int, samples: int, rps: int, seed0: int = PRETRAIN_SEED0,
                               exclude: Sequence[int] = (), progress: bool = False) -> list[Dataset]:
    """One workcell-labelled dataset per pretraining robot."""
    from tqdm import tqdm

    out = []
    for inst in tqdm(pretraining_instances(n_instances, seed0, exclude), desc="pretraining robots", unit="robot",
                     disable=not progress):
        out.append(simulated_robot(inst, samples, rps, seed=int(inst.seed) * 10 + 3)[0])
    return out


# --------------------------------------------------------------------------------------------------
# the commands


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pretrain-localiser", description=__doc__.splitlines()[0])
    p.add_argument("data", type=Path, nargs="*", help="dataset folders or original-layout CSVs (one robot each)")
    p.add_argument("--out", type=Path, required=True, help="the model file to write")
    p.add_argument("--sim-instances", type=int, default=0, help="simulated robots drawn in-process (default 0)")
    p.add_argument("--sim-samples", type=int, default=500, help="samples per simulated robot (default 500)")
    p.add_argument("--sim-rps", type=int, default=100, help="reference points per simulated robot (default 100)")
    p.add_argument("--instance-seed0", type=int, default=PRETRAIN_SEED0, help="first simulated instance seed")
    p.add_argument("--exclude-instance", type=int, action="append", default=[],
                   help="an instance seed never to pretrain on (the robot to adapt to); repeatable")
    p.add_argument("--format", default="auto", choices=("auto", "folder", "original"), help="DATA layout")
    p.add_argument("--scaling", default=None, help="scaling preset or 'meta' (default: from the first dataset)")
    p.add_argument("--recipe", default=None, help="torch recipe (default pretrain-stereo)")
    p.add_argument("--epochs", type=int, default=None, help="override the recipe's steps")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None, help="progress bars")
    return p


def pretrain_command(args: argparse.Namespace) -> dict:
    from calibrationless.dataset.scaling import choose_scaling
    from calibrationless.features import ScalingLimits
    from calibrationless.modelfile import save_localiser
    from calibrationless.pretrain import PRETRAIN_RECIPE, pretrain
    from calibrationless.train import resolve_recipe

    if args.sim_instances < 0 or args.sim_samples < 2 or args.sim_rps < 1:
        raise ValueError("--sim-instances must be >= 0, --sim-samples >= 2 and --sim-rps >= 1")
    if args.epochs is not None and args.epochs < 1:
        raise ValueError(f"--epochs must be >= 1, got {args.epochs}")
    if not args.data and args.sim_instances == 0:
        raise ValueError("nothing to pretrain on: give dataset folders or --sim-instances N")
    if args.out.is_dir():
        raise ValueError(f"--out {args.out} is a folder; give the model file to write")
    recipe = resolve_recipe(args.recipe) if args.recipe else PRETRAIN_RECIPE
    if recipe.engine != "torch":
        raise ValueError(f"recipe {recipe.name}: pretraining needs a torch recipe (adaptation continues it)")
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    datasets = [load_dataset(d, args.format) for d in args.data]
    if args.sim_instances:
        datasets += simulated_pretraining_data(args.sim_instances, args.sim_samples, args.sim_rps,
                                               args.instance_seed0, args.exclude_instance, progress)
    scaling = (choose_scaling(datasets[0], args.scaling) if args.data or args.scaling
               else ScalingLimits.from_dict(datasets[0].meta["scaling"]))
    t0 = time.perf_counter()
    model = pretrain(datasets, scaling, recipe, seed=args.seed, epochs=args.epochs, progress=progress)
    model.meta["pretrained"]["sources"] = [str(d) for d in args.data] + (
        [f"sim instances {args.sim_instances} from seed {args.instance_seed0}, excluding {args.exclude_instance}"]
        if args.sim_instances else [])
    model.meta["scaling_name"] = scaling.name
    path = save_localiser(args.out, model)
    return {"model_file": str(path), "instances": len(datasets), "samples": sum(len(d) for d in datasets),
            "recipe": recipe.name, "seconds": time.perf_counter() - t0}


def adapt_command(args: argparse.Namespace) -> dict:
    """``train-localiser DATA --init MODEL``: adapt the pretrained model on the split's training part
    (the way chosen by reference-point-fold CV inside it), evaluate on its test part, save."""
    from calibrationless.dataset import make_split
    from calibrationless.modelfile import load_localiser, save_localiser
    from calibrationless.pretrain import AdaptConfig, adapt
    from calibrationless.pretrain.adapt import mae_mm
    from calibrationless.report import write_metrics
    from calibrationless.train import predict

    if args.resume is not None:
        raise ValueError("--init and --resume exclude each other")
    pre = load_localiser(args.init)
    if "pretrained" not in pre.meta:
        log.warning("%s was not written by pretrain-localiser; adapting it all the same", args.init)
    ds = load_dataset(args.data, args.format)
    frame = str(pre.meta.get("pretrained", {}).get("frame", ds.label_frame))
    if frame != ds.label_frame:
        raise ValueError(f"{args.data}: targets in the {ds.label_frame} frame, the model {args.init} in {frame}")
    sp = make_split(args.split, ds.rp_id if args.split == "rp" else len(ds), args.seed)
    tr, te = ds.subset(sp.train), ds.subset(sp.test)
    t0 = time.perf_counter()
    ad = adapt(pre, tr.features, tr.targets_m, tr.rp_id, AdaptConfig(seed=args.seed))
    test_mae = mae_mm(predict(ad.model, te.features)[0], te.targets_m)
    ad.model.meta["adapted"]["init_file"] = str(args.init)
    args.out.mkdir(parents=True, exist_ok=True)
    path = save_localiser(args.out / "model.json", ad.model)
    metrics = {"data": str(args.data), "init": str(args.init), "split": args.split, "seed": args.seed,
               "n_train": len(tr), "n_test": len(te), "choice": ad.choice, "cv_mae_mm": ad.cv_mae_mm,
               "mae_mm": test_mae, "model_file": str(path), "wall_seconds": time.perf_counter() - t0}
    write_metrics(args.out / "metrics.json", metrics)
    return metrics


def print_adapt_summary(m: dict) -> None:
    print(f"adapted {m['init']} to {m['data']}, {m['split']} split: {m['n_train']} train / {m['n_test']} test, "
          f"chose {m['choice']} by reference-point-fold CV")
    for a in ("x", "y", "z"):
        print(f"  MAE {a.upper()}: {m['mae_mm'][a]:7.1f} mm")
    print(f"  model: {m['model_file']}")


def main(argv: list[str] | None = None) -> int:
    init_logging()
    args = build_parser().parse_args(argv)
    try:
        res = pretrain_command(args)
    except (DatasetError, ModelFileError, ValueError, OSError) as exc:
        print(f"pretrain-localiser: {exc}", file=sys.stderr)
        return 2
    print(f"pretrained {res['recipe']} on {res['instances']} robot(s), {res['samples']} samples, "
          f"{res['seconds']:.1f} s: {res['model_file']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
