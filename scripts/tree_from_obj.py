#!/usr/bin/env python3
"""Write a siroh tree file (README "Tree files") from Python, standard library only.

    python3 scripts/tree_from_obj.py MESH.obj OUT.bin [sah|siroh|exact]

An example of a tree made by another builder: a median split on the longest axis of the centroid
box, leaves of at most 4 triangles, over the triangles of a simple OBJ (`v` and `f` lines, one
object, polygons fanned v0, vi, vi+1 as siroh does, no zero-area faces). Primitive i is siroh's
triangle i, so the order must be siroh's load order. Boxes are the f32 min/max of the f32
vertices, so they are tight as `validate()` checks them. Then e.g.:

    siroh validate MESH.obj --tree OUT.bin
"""
import struct
import sys

LEAF_BIT = 0x8000_0000
HEURISTIC = {"sah": 0, "siroh": 1, "exact": 2}


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def read_obj(path):
    verts, tris = [], []
    for line in open(path):
        w = line.split()
        if not w:
            continue
        if w[0] == "v":
            verts.append(tuple(f32(float(c)) for c in w[1:4]))
        elif w[0] == "f":
            idx = [int(t.split("/")[0]) for t in w[1:]]
            idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
            for k in range(1, len(idx) - 1):
                tris.append((verts[idx[0]], verts[idx[k]], verts[idx[k + 1]]))
    return tris


def build(boxes):
    """Nodes as (min, max, a, b), root first, children after their parent; and the order."""
    order = list(range(len(boxes)))
    nodes = []

    def union(ids):
        lo = tuple(min(boxes[i][0][a] for i in ids) for a in range(3))
        hi = tuple(max(boxes[i][1][a] for i in ids) for a in range(3))
        return lo, hi

    def emit(first, count):
        at = len(nodes)
        ids = order[first:first + count]
        lo, hi = union(ids)
        nodes.append(None)
        if count <= 4:
            nodes[at] = (lo, hi, first | LEAF_BIT, count)
            return at
        cent = lambda i, a: boxes[i][0][a] + boxes[i][1][a]
        axis = max(range(3), key=lambda a: max(cent(i, a) for i in ids) - min(cent(i, a) for i in ids))
        order[first:first + count] = sorted(ids, key=lambda i: cent(i, axis))
        half = count // 2
        left = emit(first, half)
        right = emit(first + half, count - half)
        nodes[at] = (lo, hi, left, right)
        return at

    emit(0, len(boxes))
    return nodes, order


def write_tree(path, nodes, order, heuristic="sah"):
    with open(path, "wb") as f:
        f.write(b"SIROHBVH")
        f.write(struct.pack("<6I", 1, 32, HEURISTIC[heuristic], len(nodes), len(order), 0))
        for lo, hi, a, b in nodes:
            f.write(struct.pack("<6f2I", *lo, *hi, a, b))
        f.write(struct.pack(f"<{len(order)}I", *order))


def main():
    if len(sys.argv) not in (3, 4):
        sys.exit(__doc__)
    tris = read_obj(sys.argv[1])
    boxes = [tuple(tuple(fn(v[a] for v in t) for a in range(3)) for fn in (min, max)) for t in tris]
    nodes, order = build(boxes)
    write_tree(sys.argv[2], nodes, order, sys.argv[3] if len(sys.argv) == 4 else "sah")
    print(f"{sys.argv[2]}: {len(nodes)} nodes over {len(order)} triangles")


if __name__ == "__main__":
    main()
