#!/usr/bin/env python3
"""Ratio table (ours / peer) from the JSON of `siroh compare --json FILE` (docs/PEERS.md).

Usage: scripts/peers-summary.py docs/peers/run2/compare.json
"""
import json
import sys


def main(path):
    d = json.load(open(path))
    print("| Scene | build: ours binned SAH / bvh (1 thread) | / Embree (1 thread) | / obvhs PLOC fast (1 thread) "
          "| SAH cost: ours binned SAH / bvh | / obvhs medium | interior cost/ray: ours sweep SIROH / bvh "
          "| / obvhs medium | / obvhs fast | Mrays/s ours CPU / Embree: primary | diffuse | interior "
          "| Mrays/s ours Vulkan / Embree: primary | diffuse | interior |")
    print("|" + "---|" * 15)
    for s in d["scenes"]:
        b = {(x["family"], x["builder"], x["threads"]): x["build_ms"]["median"] for x in s["builds"]}
        t = {x["tree"]: x for x in s["trees"]}
        q = {(x["tree"], x["rays"]): x["measured_cost"] for x in s["quality"]}
        sp = {}
        for x in s["speed"]:
            sp.setdefault(x["rays"], []).append((x["variant"], x["mrays_per_s"]))

        def best(kind, prefix):
            v = [m for n, m in sp.get(kind, []) if n.startswith(prefix)]
            return max(v) if v else float("nan")

        ours_ms = b[("ours", "binned SAH", 1)]
        row = [s["scene"],
               ours_ms / b[("bvh", "binned SAH", 1)],
               ours_ms / b[("embree", "BVH (medium quality)", 1)],
               ours_ms / b[("obvhs", "PLOC fast", 1)],
               t["ours binned SAH"]["sah_cost"] / t["bvh binned SAH"]["sah_cost"],
               t["ours binned SAH"]["sah_cost"] / t["obvhs PLOC medium"]["sah_cost"]]
        oi = q[("ours sweep SIROH", "interior")]
        row += [oi / q[("bvh binned SAH", "interior")],
                oi / q[("obvhs PLOC medium", "interior")],
                oi / q[("obvhs PLOC fast", "interior")]]
        for pre in ("ours CPU", "ours Vulkan"):
            for k in ("primary", "diffuse", "interior"):
                row.append(best(k, pre) / best(k, "Embree"))
        print("| " + " | ".join([row[0]] + [f"{x:.2f}" for x in row[1:]]) + " |")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: peers-summary.py COMPARE.json")
    main(sys.argv[1])
