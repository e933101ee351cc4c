"""Which robot a dataset was recorded on: its profile, instance seed and an instance fingerprint.

A localiser belongs to one robot; the fingerprint is the same on every machine (values rounded before hashing).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any


def robot_identity(dataset) -> dict:
    """What names the robot a dataset was recorded on (a localiser belongs to one robot)."""
    meta = dataset.meta if isinstance(dataset.meta, dict) else {}
    ident: dict = {}
    if "profile" in meta:
        ident["profile"] = meta["profile"]
    if "instance_seed" in meta:
        ident["instance_seed"] = meta["instance_seed"]
    instance = meta.get("robot_instance")
    if isinstance(instance, dict) and "file" in instance and dataset.source:
        # a collection stores the instance beside its samples and names the file in meta.json
        if "seed" in instance:
            ident.setdefault("instance_seed", instance["seed"])
        path = Path(dataset.source) / str(instance["file"])
        instance = json.loads(path.read_text()) if path.is_file() else None
    if isinstance(instance, dict):
        ident["instance_fingerprint"] = instance_fingerprint(instance)
    return ident


def _rounded(value: Any) -> Any:
    if isinstance(value, float):
        return float(f"{value:.10g}") + 0.0  # + 0.0: -0.0 and 0.0 hash alike
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_rounded(v) for v in value]
    return value


def instance_fingerprint(instance: dict) -> str:
    """A robot instance's identity, the same on every machine.

    An instance drawn from its seed on another CPU may differ in the last ulp of its trig-derived
    values, so the hash is taken over values rounded to 10 significant digits.
    """
    blob = json.dumps(_rounded(instance), sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]
