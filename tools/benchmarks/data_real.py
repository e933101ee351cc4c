"""``bench data`` section ``real``: sim to real on the authors' iCub + Katana data: pretrained on simulated
iCubs placed like their workcell, fine-tuned on 10-100 % of the rp split's training reference points,
against the same net from scratch (how in ``docs/transfer.md``)."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import time

import numpy as np

from calibrationless import train
from calibrationless.dataset import Dataset, load_dataset, make_split
from calibrationless.features import AXES, preset
from calibrationless.identify import IdentificationError, IdentifyConfig, identify
from calibrationless.pretrain import PRETRAIN_RECIPE, AdaptCandidate, AdaptConfig, adapt, pretrain
from calibrationless.pretrain.adapt import CANDIDATES, mae_mm, mean_mm
from sim_devices.instance import RobotInstance
from tools.benchmarks.peers import REAL_FRACTIONS, _real_path
from tools.pretrain_localiser import PRETRAIN_SEED0, pretraining_instances, simulated_robot

log = logging.getLogger(__name__)

SAMPLES_PER_RP = 5
REAL_FINETUNE = (*CANDIDATES, AdaptCandidate("finetune-1e-3x1500", "finetune", lr=1e-3, epochs=1500))
QUICK_CANDIDATES = ("pretrained", "last-layer-1", "inputs-0.1", "finetune-1e-3", "finetune-1e-3x1500")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--real-csv", type=str, default=None, help="the authors' CSV (default: the shared copy)")
    parser.add_argument("--real-instances", type=int, default=None, help="simulated iCubs (default 20; quick 6)")
    parser.add_argument("--real-samples", type=int, default=None,
                        help="samples per simulated iCub (default 500; quick 250)")
    parser.add_argument("--real-epochs", type=int, default=None,
                        help="pretraining and from-scratch steps (default 3000; quick 800)")
    parser.add_argument("--real-split-seeds", type=str, default=None, help="rp split seeds (default 0,1,2; quick 0)")


def placed_like(instance: RobotInstance, root_T_katana: np.ndarray, katana_min_m, katana_max_m) -> RobotInstance:
    """The instance with its reference-point workspace where the authors' target range lies (root frame)."""
    corners = np.array([[x, y, z] for x in (katana_min_m[0], katana_max_m[0]) for y in (katana_min_m[1],
                        katana_max_m[1]) for z in (katana_min_m[2], katana_max_m[2])])
    root = corners @ root_T_katana[:3, :3].T + root_T_katana[:3, 3]
    layout = dataclasses.replace(instance.layout, block_workspace_min_m=tuple(root.min(axis=0).tolist()),
                                 block_workspace_max_m=tuple(root.max(axis=0).tolist()))
    return dataclasses.replace(instance, layout=layout)


def simulated_icubs(n: int, samples: int, root_T_katana: np.ndarray, scaling) -> list[Dataset]:
    """Workcell-labelled simulated iCubs, their labels in the authors' Katana frame."""
    katana_T_root = np.linalg.inv(root_T_katana)
    out = []
    for inst in pretraining_instances(n, PRETRAIN_SEED0 + 50_000):
        placed = placed_like(inst, root_T_katana, scaling.target_min_m, scaling.target_max_m)
        try:
            ds, _ = simulated_robot(placed, samples, max(1, samples // SAMPLES_PER_RP), int(inst.seed) * 10 + 7)
        except Exception as exc:  # a robot the sampler cannot place in that workspace is skipped, and said
            log.warning("simulated iCub %s skipped: %s", inst.seed, exc)
            continue
        ds.targets_m = ds.targets_m @ katana_T_root[:3, :3].T + katana_T_root[:3, 3]
        ds.meta = {**ds.meta, "label_frame": "katana"}
        out.append(ds)
    if not out:
        raise RuntimeError("real: no simulated iCub could be placed like the authors' workcell")
    return out


def _fractions(ds: Dataset, seed: int, fractions) -> tuple[dict[int, np.ndarray], np.ndarray]:
    sp = make_split("rp", ds.rp_id, seed)
    train_rps = np.unique(ds.rp_id[sp.train])
    order = np.random.default_rng(seed).permutation(train_rps)
    idx = {}
    for pct in fractions:
        keep = order[: max(2, int(round(pct / 100 * train_rps.size)))]
        idx[pct] = sp.train[np.isin(ds.rp_id[sp.train], keep)]
    return idx, sp.test


def run(args: argparse.Namespace) -> dict:
    quick = bool(getattr(args, "quick", False))
    path = _real_path(argparse.Namespace(real=args.real_csv))
    if path is None:
        print("bench data real: the authors' data not found (skipped)")
        return {"available": False}
    t_start = time.perf_counter()
    epochs = args.real_epochs or (800 if quick else 3000)
    recipe = dataclasses.replace(PRETRAIN_RECIPE, epochs=epochs)
    cands = REAL_FINETUNE
    if quick:
        recipe = dataclasses.replace(recipe, name="pretrain-stereo[quick]", hidden=(32, 32), ensemble=2)
        cands = tuple(dataclasses.replace(c, epochs=c.epochs // 2) if c.kind == "finetune" else c for c in cands
                      if c.name in QUICK_CANDIDATES)
    n_inst = args.real_instances or (6 if quick else 20)
    samples = args.real_samples or (250 if quick else 500)
    seeds = [int(s) for s in (args.real_split_seeds or ("0" if quick else "0,1,2")).split(",")]
    ds = load_dataset(path)
    scaling = preset("authors")
    res: dict = {"available": True, "quick": quick, "recipe": recipe.name, "epochs": epochs, "split_seeds": seeds,
                 "fractions": list(REAL_FRACTIONS), "per_seed": [], "finetune": {"mae_mm": {}},
                 "scratch": {"mae_mm": {}}, "pretrained_only": {"mae_mm": {}}}
    for seed in seeds:
        idx, test = _fractions(ds, seed, REAL_FRACTIONS)
        smallest = idx[min(REAL_FRACTIONS)]
        try:
            ident = identify(ds.features[smallest], ds.targets_m[smallest], "katana", IdentifyConfig())
        except IdentificationError as exc:
            raise RuntimeError(f"real: the workcell's placement could not be identified: {exc}") from None
        root_T_katana = np.asarray(ident.root_T_target)
        t0 = time.perf_counter()
        sims = simulated_icubs(n_inst, samples, root_T_katana, scaling)
        pre = pretrain(sims, scaling, recipe, seed=seed)
        entry: dict = {"seed": seed, "root_T_katana": root_T_katana.round(6).tolist(), "sim_robots": len(sims),
                       "pretrain_seconds": time.perf_counter() - t0, "n_test": int(test.size), "fractions": {}}
        te = ds.subset(test)
        entry["pretrained_only"] = mae_mm(train.predict(pre, te.features)[0], te.targets_m)
        sim_t = np.concatenate([d.targets_m for d in sims])
        real_t = ds.targets_m[np.concatenate(list(idx.values()))]
        entry["sim_target_range_m"] = [sim_t.min(axis=0).round(3).tolist(), sim_t.max(axis=0).round(3).tolist()]
        entry["real_train_target_range_m"] = [real_t.min(axis=0).round(3).tolist(),
                                              real_t.max(axis=0).round(3).tolist()]
        for pct, rows in idx.items():
            tr = ds.subset(rows)
            ad = adapt(pre, tr.features, tr.targets_m, tr.rp_id, AdaptConfig(candidates=cands, folds=3, seed=seed))
            scratch = train.fit(recipe, tr.features, tr.targets_m, scaling, seed=seed)[0]
            entry["fractions"][str(pct)] = {
                "n_train": len(tr), "reference_points": tr.n_reference_points, "choice": ad.choice,
                "cv_mae_mm": ad.cv_mae_mm,
                "finetune": mae_mm(train.predict(ad.model, te.features)[0], te.targets_m),
                "scratch": mae_mm(train.predict(scratch, te.features)[0], te.targets_m)}
            f = entry["fractions"][str(pct)]
            log.info("real seed %d, %d%%: fine-tuned %.1f (%s), scratch %.1f mm", seed, pct, mean_mm(f["finetune"]),
                     ad.choice, mean_mm(f["scratch"]))
        res["per_seed"].append(entry)
    for pct in map(str, REAL_FRACTIONS):
        for key in ("finetune", "scratch"):
            res[key]["mae_mm"][pct] = {a: float(np.median([e["fractions"][pct][key][a] for e in res["per_seed"]]))
                                       for a in AXES}
    res["pretrained_only"]["mae_mm"] = {a: float(np.median([e["pretrained_only"][a] for e in res["per_seed"]]))
                                        for a in AXES}
    res["wall_seconds"] = time.perf_counter() - t_start
    _print(res)
    return res


def _fmt(m: dict[str, float]) -> str:
    return " ".join(f"{m[a]:7.1f}" for a in AXES)


def _print(res: dict) -> None:
    print(f"bench data real: the authors' data, rp split (seeds {res['split_seeds']}, median), pretrained "
          f"{res['recipe']} on {res['per_seed'][0]['sim_robots']} simulated iCubs placed like their workcell; "
          f"MAE mm x y z on held-out reference points")
    print(f"  {'pretrained only':22s} {_fmt(res['pretrained_only']['mae_mm'])}")
    for pct in res["finetune"]["mae_mm"]:
        choices = [e["fractions"][pct]["choice"] for e in res["per_seed"]]
        print(f"  {pct:>3s}% {'fine-tuned':17s} {_fmt(res['finetune']['mae_mm'][pct])}   chose {choices}")
        print(f"  {pct:>3s}% {'scratch':17s} {_fmt(res['scratch']['mae_mm'][pct])}")
    print(f"real wall time {res['wall_seconds']:.0f} s")


def summary_rows(result: dict) -> list[tuple[str, object, object, str]]:
    if not result.get("available"):
        return []
    return [(f"real rp {pct}% fine-tuned vs scratch MAE mm", mean_mm(result["finetune"]["mae_mm"][pct]),
             mean_mm(result["scratch"]["mae_mm"][pct]), "informational (sim to real)")
            for pct in result["finetune"]["mae_mm"]]
