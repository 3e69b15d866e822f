"""Compare two plan folders of one recipe (`drapecell plan --out`): stroke labels, trajectories
(q, dq, ddq), planned tool paths, planned forces and body clearances, planned coverage and the
steps' metrics; prints the largest absolute difference of each and exits 0 only when the plans
are the same to the bit (for checking that a change to the planner keeps its plans).

Run: .venv/bin/python bench/compare_plans.py RECIPE FOLDER_A FOLDER_B
"""

import sys
import zipfile
from pathlib import Path

import numpy as np

from drapecell.core.plan_file import PLAN_FILE, loads_plans
from drapecell.core.planning import PlanScene
from drapecell.core.recipe import load_recipe
from drapecell.core.runtime import plugin_host_for


def load(recipe: Path, folder: Path):
    host = plugin_host_for(recipe)
    scene = PlanScene.of(load_recipe(recipe, host=host), host)
    with zipfile.ZipFile(folder / PLAN_FILE) as z:
        return loads_plans(z.read("plans.pickle"), scene)


def main() -> int:
    recipe, a, b = (Path(x) for x in sys.argv[1:4])
    pa, pb = load(recipe, a), load(recipe, b)
    sa = [s for p in pa for s in getattr(p, "strokes", [])]
    sb = [s for p in pb for s in getattr(p, "strokes", [])]
    la, lb = [s.label for s in sa], [s.label for s in sb]
    print(f"strokes: {len(sa)} vs {len(sb)}; labels equal: {la == lb}")
    worst = {"q": 0.0, "dq": 0.0, "ddq": 0.0, "path": 0.0, "force": 0.0, "clearance": 0.0}
    shape_mismatch = 0
    for x, y in zip(sa, sb):
        for key in ("q", "dq", "ddq"):
            u, v = getattr(x.trajectory, key), getattr(y.trajectory, key)
            if u.shape != v.shape:
                shape_mismatch += 1
                continue
            worst[key] = max(worst[key], float(np.abs(u - v).max(initial=0.0)))
        if x.path.T.shape == y.path.T.shape:
            worst["path"] = max(worst["path"], float(np.abs(x.path.T - y.path.T).max(initial=0.0)))
        else:
            shape_mismatch += 1
        if x.planned_force_n.shape == y.planned_force_n.shape:
            worst["force"] = max(worst["force"], float(np.abs(x.planned_force_n - y.planned_force_n).max(initial=0.0)))
        worst["clearance"] = max(worst["clearance"], abs(x.clearance_m - y.clearance_m))
    print("shape mismatches:", shape_mismatch)
    print("max abs differences:", {k: f"{v:.3g}" for k, v in worst.items()})
    ca = [p.metrics.get("planned_coverage", {}) for p in pa]
    cb = [p.metrics.get("planned_coverage", {}) for p in pb]
    print("coverage equal:", ca == cb)
    if ca != cb:
        print(" a:", ca, "\n b:", cb)
    ma = [{k: v for k, v in p.metrics.items()} for p in pa]
    mb = [{k: v for k, v in p.metrics.items()} for p in pb]
    print("metrics equal:", ma == mb)
    if ma != mb:
        for m, n in zip(ma, mb):
            for k in sorted(set(m) | set(n)):
                if m.get(k) != n.get(k):
                    print(f"  {k}: {m.get(k)!r} vs {n.get(k)!r}")
    same = la == lb and shape_mismatch == 0 and all(v == 0.0 for v in worst.values()) and ca == cb
    print("IDENTICAL" if same else "DIFFERENT")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
