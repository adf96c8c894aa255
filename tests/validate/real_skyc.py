"""The real Skybrush test show (shared/reference/formats), rewritten the way other exports differ.

The reference file is a 3-drone show with homes 5 m apart on a line and no ``settings.validation``
block. :func:`variant` writes a copy with a validation block and drone_02 moved towards drone_01 by
``shift_m`` (its home and every trajectory point), which is how a real export ends up with homes
4.99997 m apart under a 5 m ``minDistance``.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

REFERENCE = Path("/work/shared/reference/formats/skybrush-test-show.skyc")
if not REFERENCE.exists():  # a checkout with the shared tree beside it
    REFERENCE = Path(__file__).resolve().parents[3] / "shared" / "reference" / "formats" / "skybrush-test-show.skyc"

MOVED = "drones/drone_02/trajectory.json"


def variant(tmp_path: Path, validation: dict | None, shift_m: float = 0.0, name: str = "show.skyc") -> Path:
    """A copy of the reference show with ``settings.validation = validation`` (None: no block)
    and drone_02 moved by ``shift_m`` along NWU x, towards drone_01 (homes 17.5 and 12.5 m)."""
    with zipfile.ZipFile(REFERENCE) as zf:
        members = {n: zf.read(n) for n in zf.namelist() if not n.endswith("/")}
    doc = json.loads(members["show.json"])
    if validation is not None:
        doc.setdefault("settings", {})["validation"] = validation
    drone = doc["swarm"]["drones"][1]["settings"]
    assert drone["trajectory"]["$ref"].startswith("./" + MOVED)
    drone["home"][0] += shift_m
    traj = json.loads(members[MOVED])
    for point in traj["points"]:
        point[1][0] += shift_m
        for control in point[2]:
            control[0] += shift_m
    members["show.json"] = json.dumps(doc).encode()
    members[MOVED] = json.dumps(traj).encode()
    out = tmp_path / name
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        for n, data in members.items():
            zf.writestr(n, data)
    return out
