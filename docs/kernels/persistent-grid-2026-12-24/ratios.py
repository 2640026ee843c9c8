#!/usr/bin/env python3
"""Per row (scene, rays, kernel) of `siroh kernels --json` files: the kernel's time over the
watertight baseline's in the same run, as the geometric mean of the per-(frame, round) ratios,
for every JSON in the folder given (default: this script's folder, recursively)."""
import glob, json, math, os, sys

root = sys.argv[1] if len(sys.argv) > 1 else os.path.dirname(os.path.abspath(__file__))
res = {}
for f in sorted(glob.glob(os.path.join(root, "**", "*.json"), recursive=True)):
    tag = os.path.relpath(f, root)[:-5]
    d = json.load(open(f))
    base = {(r["scene"], r["rays"]): r for r in d["rows"] if r["kernel"] == "watertight"}
    for r in d["rows"]:
        if r["kernel"] == "watertight":
            continue
        b = base[(r["scene"], r["rays"])]
        lr = [math.log(x / y) for fx, fy in zip(r["gpu_ns"], b["gpu_ns"]) for x, y in zip(fx, fy)]
        res.setdefault((r["scene"], r["rays"], r["kernel"]), {})[tag] = sum(lr) / len(lr)
for k, v in sorted(res.items()):
    print(*k, " ".join(f"{t}:{100 * (math.exp(m) - 1):+.1f}%" for t, m in sorted(v.items())))
