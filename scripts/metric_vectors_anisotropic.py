#!/usr/bin/env python3
"""Reference p_exact (SPEC.md §2) for anisotropic and flat scenes, independent of the Rust code.

Writes tests/data/metric_vectors_anisotropic.json, which `src/bvh/tests.rs` reads
(`exact_metric_matches_anisotropic_reference_vectors`). Needs mpmath (`pip install mpmath`).

    python3 scripts/metric_vectors_anisotropic.py

Each p_exact is the 32-term closed form G of SPEC §2 per slab, summed in mpmath at 60 significant
digits and again at 100; the script fails unless the two agree to 1e-25 relative (the closed form
loses about (L/l)^2 to cancellation, l the node's and L the scene's scale, at most ~1e16 here).
It first checks the closed form itself, independently of any Rust code: the third mixed derivative
of G against the integrand atan(xy/(hr)) (mpmath numerical differentiation), and the 46 shared
vectors of ../shared/reference/metric_vectors.json, whose p_exact came from scipy's adaptive
quadrature of the solid angle (metrics.py), reproduced to 1e-8.

Flat scenes follow the documented convention of src/bvh/metric.rs (module docs): the scene box is
widened symmetrically to the minimum thickness t = max(1e-6 * longest edge, 1e-9 * largest
coordinate magnitude, 1e-30) on every axis thinner than t; on a flat axis every node spans the
widened scene, on a thin (not flat) one every node grows by the scene's widening on each side. The widening is computed here in IEEE double, the same operations as the Rust
code (grow = (t - e) * 0.5; lo - grow, hi + grow), and the JSON records the widened scene used.
"""
import json, os, random, sys
import mpmath as mp

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "..", "tests", "data", "metric_vectors_anisotropic.json")


def G(x, y, h):
    """Triple antiderivative of atan(xy / (h r)) (SPEC §2); vanishing factors give 0."""
    r = mp.sqrt(x * x + y * y + h * h)
    if r == 0:
        return mp.mpf(0)
    ath = lambda a: mp.atanh(a / r) if abs(a) < r else mp.mpf(0)
    t = x * y * h * mp.atan2(x * y, h * r) if h > 0 else mp.mpf(0)
    return (t + x * (h * h - y * y) / 2 * ath(x) + y * (h * h - x * x) / 2 * ath(y)
            + (x * x + y * y) * r / 2 - r ** 3 / 3)


def slab_geoms(slo, shi, lo, hi):
    """Per slab R'_i of positive volume: face [a1,a2]x[b1,b2], lateral bounds, depth."""
    for ax in range(3):
        u, v = (ax + 1) % 3, (ax + 2) % 3
        lat_vol = (shi[u] - slo[u]) * (shi[v] - slo[v])
        for depth in (lo[ax] - slo[ax], shi[ax] - hi[ax]):
            if depth <= 0 or lat_vol <= 0:
                continue
            yield (lo[u], hi[u]), (lo[v], hi[v]), (slo[u], shi[u]), (slo[v], shi[v]), depth


def p_exact_closed(slo, shi, lo, hi, dps):
    with mp.workdps(dps):
        slo = [mp.mpf(c) for c in slo]; shi = [mp.mpf(c) for c in shi]
        lo = [mp.mpf(c) for c in lo]; hi = [mp.mpf(c) for c in hi]
        total = (hi[0] - lo[0]) * (hi[1] - lo[1]) * (hi[2] - lo[2])
        for (a1, a2), (b1, b2), (u1, u2), (v1, v2), d in slab_geoms(slo, shi, lo, hi):
            acc = mp.mpf(0)
            for a, sa in ((a2, 1), (a1, -1)):
                for b, sb in ((b2, 1), (b1, -1)):
                    for x, sx in ((a - u1, 1), (a - u2, -1)):
                        for y, sy in ((b - v1, 1), (b - v2, -1)):
                            acc += sa * sb * sx * sy * (G(x, y, d) - G(x, y, mp.mpf(0)))
            total += acc / (4 * mp.pi)
        vol = (shi[0] - slo[0]) * (shi[1] - slo[1]) * (shi[2] - slo[2])
        return total / vol


def self_check():
    """Independent checks of the closed form: (1) d^3 G / dx dy dh = atan(xy / (h r)) by mpmath's
    numerical differentiation at random points, including anisotropic ones; (2) the 46 vectors of
    ../shared/reference/metric_vectors.json (p_exact by scipy adaptive quadrature of the solid angle,
    made by metrics.py), reproduced by this closed form."""
    rng = random.Random(5)
    with mp.workdps(40):
        worst = mp.mpf(0)
        for _ in range(20):
            x, y, h = (mp.mpf(rng.choice((1e-3, 1, 1e3)) * rng.uniform(-1, 1)) for _ in range(3))
            h = abs(h)
            want = mp.atan(x * y / (h * mp.sqrt(x * x + y * y + h * h)))
            got = mp.diff(lambda a, b, c: G(a, b, c), (x, y, h), (1, 1, 1))
            worst = max(worst, abs(got - want) / max(abs(want), mp.mpf('1e-30')))
        print(f"d3G/dxdydh vs atan(xy/(hr)): worst relative difference {mp.nstr(worst, 3)}")
        assert worst < 1e-15
    ref = os.path.join(HERE, "..", "..", "shared", "reference", "metric_vectors.json")
    if not os.path.exists(ref):
        ref = os.path.join(os.environ.get("SIROH_REFERENCE_DIR", ""), "metric_vectors.json")
    if os.path.exists(ref):
        cases = json.load(open(ref))["cases"]
        worst = max(abs(p_exact_closed(c["scene_lo"], c["scene_hi"], c["node_lo"], c["node_hi"], 60)
                        / c["p_exact"] - 1) for c in cases)
        print(f"{len(cases)} shared reference vectors (quadrature): worst relative difference "
              f"{mp.nstr(worst, 3)}")
        assert worst < 1e-8
    else:
        print("shared reference vectors not found (set SIROH_REFERENCE_DIR): check (2) skipped")


def widened(slo, shi):
    """The documented minimum-thickness widening of src/bvh/metric.rs, in IEEE double."""
    e = [max(h - l, 0.0) for l, h in zip(slo, shi)]
    coord = max(max(abs(c) for c in slo), max(abs(c) for c in shi))
    t = max(max(e) * 1e-6, coord * 1e-9, 1e-30)
    grow = [max(t - ei, 0.0) * 0.5 for ei in e]
    lo = [l - g for l, g in zip(slo, grow)]
    hi = [h + g for h, g in zip(shi, grow)]
    return lo, hi, [g > 0.0 for g in grow], grow


def cases():
    out = []
    def add(slo, shi, lo, hi, note):
        out.append((list(map(float, slo)), list(map(float, shi)), list(map(float, lo)),
                    list(map(float, hi)), note))

    # Long scenes, 1e3:1 (each long axis in turn) and thin ones, 1:1e3.
    for name, ext in (("1000x1x1", (1000.0, 1.0, 1.0)), ("1x1000x1", (1.0, 1000.0, 1.0)),
                      ("1x1x1000", (1.0, 1.0, 1000.0)), ("1x1x0.001", (1.0, 1.0, 1e-3)),
                      ("0.001x1x1", (1e-3, 1.0, 1.0)), ("1x0.001x0.001", (1.0, 1e-3, 1e-3)),
                      ("1000x1000x1", (1000.0, 1000.0, 1.0))):
        S0, S1 = (0.0, 0.0, 0.0), ext
        at = lambda f: [f[k] * ext[k] for k in range(3)]
        # Fractions of the scene per axis, the first being the scene's odd (long or thin) axis.
        rows = [
            ((0.5, 0.2, 0.3), (0.501, 0.8, 0.7), "node small against the odd axis, mid-scene"),
            ((0.5, 0.0, 0.0), (0.5005, 1.0, 1.0), "cross-section spanning the other two axes"),
            ((0.25, 0.0, 0.45), (0.2502, 0.1, 0.55), "small node touching a side along the odd axis"),
            ((0.0, 0.0, 0.0), (0.001, 0.1, 0.1), "small node in a corner"),
            ((0.999, 0.9, 0.9), (1.0, 1.0, 1.0), "small node in the far corner"),
            ((0.3, 0.4, 0.4), (0.7, 0.6, 0.6), "node 0.4 of the odd axis"),
            ((0.1, 0.45, 0.45), (0.1001, 0.55, 0.55), "tiny node, 1e-4 of the odd axis"),
            ((0.6, 0.01, 0.3), (0.6003, 0.02, 0.9), "node near (not touching) a side"),
            ((0.4, 0.0, 0.0), (0.6, 0.5, 1.0), "half-height block spanning one other axis"),
            ((0.123, 0.37, 0.05), (0.1236, 0.38, 0.95), "sliver 0.01 of one other axis"),
            ((0.0, 0.2, 0.2), (1.0, 0.8, 0.8), "rod spanning the odd axis"),
        ]
        odd = max(range(3), key=lambda k: ext[k]) if name.count("1000") == 1 else \
            min(range(3), key=lambda k: ext[k])
        perm = {0: (0, 1, 2), 1: (1, 0, 2), 2: (2, 1, 0)}[odd]
        for lo, hi, note in rows:
            lo = [lo[perm[k]] for k in range(3)]; hi = [hi[perm[k]] for k in range(3)]
            add(S0, S1, at(lo), at(hi), f"{name} (odd axis {'xyz'[odd]}): {note}")

    # Flat scenes (zero thickness), widened to the documented minimum thickness; every node spans
    # the thin axis.
    for name, S0, S1 in (("flat 1x1x0", (0.0, 0.0, 0.0), (1.0, 1.0, 0.0)),
                         ("flat 1000x0x1 at y=-0.06", (-500.0, -0.0602, -0.5), (500.0, -0.0602, 0.5)),
                         ("flat 1x1x1e-9", (0.0, 0.0, 0.0), (1.0, 1.0, 1e-9))):
        ext = [S1[k] - S0[k] for k in range(3)]
        thin = min(range(3), key=lambda k: ext[k])
        def frac(lo, hi):
            l = [S0[k] + lo[k] * ext[k] for k in range(3)]
            h = [S0[k] + hi[k] * ext[k] for k in range(3)]
            l[thin], h[thin] = S0[thin], S1[thin]
            return l, h
        for lo, hi, note in (
            ((0.3, 0.2, 0.3), (0.5, 0.4, 0.5), "node spanning the thin axis, mid-scene"),
            ((0.0, 0.0, 0.0), (0.1, 0.1, 0.1), "node in a corner"),
            ((0.45, 0.45, 0.45), (0.4501, 0.4501, 0.4501), "tiny node, 1e-4 of the scene"),
            ((0.0, 0.3, 0.3), (1.0, 0.31, 0.31), "strip across the scene"),
            ((0.2, 0.2, 0.2), (0.9, 0.9, 0.9), "large node"),
            ((0.6, 0.001, 0.6), (0.61, 0.011, 0.61), "small node near an edge"),
        ):
            l, h = frac(lo, hi)
            add(S0, S1, l, h, f"{name}: {note}")
    # A thin (not flat) scene just above the minimum thickness: nodes keep their own thickness.
    S0, S1 = (0.0, 0.0, 0.0), (1.0, 1.0, 2e-6)
    add(S0, S1, (0.3, 0.2, 0.0), (0.5, 0.4, 2e-6), "1x1x2e-6: node spanning the thin axis")
    add(S0, S1, (0.3, 0.2, 0.5e-6), (0.5, 0.4, 1.5e-6), "1x1x2e-6: node inside the thin axis")
    # Thin scenes below the minimum thickness but not flat (a floor with float noise): nodes grow
    # by the scene's widening on each side, so the price is continuous across the minimum (the
    # same node at thickness 0.99e-6 and 1.01e-6 of the scene costs about the same).
    for th in (5e-7, 9.9e-7, 1.01e-6):
        S0, S1 = (0.0, 0.0, 0.0), (1.0, 1.0, th)
        add(S0, S1, (0.3, 0.2, 0.0), (0.5, 0.4, 0.0), f"1x1x{th:g}: node of zero thickness at the bottom")
        add(S0, S1, (0.3, 0.2, th), (0.5, 0.4, th), f"1x1x{th:g}: node of zero thickness at the top")
        add(S0, S1, (0.3, 0.2, 0.0), (0.5, 0.4, th), f"1x1x{th:g}: node spanning the thin axis")
        add(S0, S1, (0.3, 0.2, 0.25 * th), (0.5, 0.4, 0.5 * th), f"1x1x{th:g}: node inside the thin axis")
        add(S0, S1, (0.45, 0.45, 0.0), (0.4501, 0.4501, 0.0), f"1x1x{th:g}: tiny flat node, 1e-4 of the scene")
    return out


def random_cases(n=260, seed=2026):
    """Random nodes in anisotropic, flat and near-minimum-thickness scenes, drawn toward the hard
    configurations: per axis a size log-uniform in [1e-6, 1] of the scene's edge, placed touching
    either side, at a gap log-uniform in [1e-5, 10] node sizes from one, or anywhere."""
    rng = random.Random(seed)
    scenes = [(1000, 1, 1), (1, 1000, 1), (1, 1, 1000), (1, 1, 1e-3), (1, 1e-3, 1), (1e-3, 1, 1),
              (1000, 1000, 1), (1, 1e-3, 1e-3), (1, 1, 0), (1, 0, 1), (1, 1, 1e-6), (4, 1, 1)]
    out = []
    for i in range(n):
        ext = scenes[i % len(scenes)]
        slo, shi = [0.0, 0.0, 0.0], [float(e) for e in ext]
        lo, hi = [0.0] * 3, [0.0] * 3
        for k in range(3):
            e = shi[k]
            if e == 0:
                continue
            size = e * 10 ** rng.uniform(-6, 0)
            mode = rng.random()
            if mode < 0.2:
                a = 0.0
            elif mode < 0.4:
                a = e - size
            elif mode < 0.7:
                g = size * 10 ** rng.uniform(-5, 1)
                a = g if rng.random() < 0.5 else e - size - g
            else:
                a = rng.uniform(0, e - size)
            a = min(max(a, 0.0), e - size)
            lo[k], hi[k] = a, min(a + size, e)
        name = "x".join(f"{c:g}" for c in ext)
        out.append((slo, shi, lo, hi, f"random {i}, scene {name}"))
    return out


def main():
    self_check()
    rows = []
    worst = mp.mpf(0)
    for slo, shi, lo, hi, note in cases() + random_cases():
        wlo, whi, wid, grows = widened(slo, shi)
        # On a flat axis the node spans the widened scene; on a thin (not flat) one it grows by
        # the scene's widening on each side, clipped to it (Box3::node_in_thickened).
        nlo, nhi = [], []
        for k in range(3):
            grow = grows[k]
            if wid[k] and shi[k] - slo[k] == 0.0:
                nlo.append(wlo[k]); nhi.append(whi[k])
            elif wid[k]:
                nlo.append(max(lo[k] - grow, wlo[k])); nhi.append(min(hi[k] + grow, whi[k]))
            else:
                nlo.append(max(lo[k], slo[k])); nhi.append(min(hi[k], shi[k]))
        p60 = p_exact_closed(wlo, whi, nlo, nhi, 60)
        p100 = p_exact_closed(wlo, whi, nlo, nhi, 100)
        with mp.workdps(100):
            d = abs(p60 / p100 - 1)
        worst = max(worst, d)
        assert d < mp.mpf('1e-25'), (note, p60, p100)
        row = {"scene_lo": slo, "scene_hi": shi, "node_lo": lo, "node_hi": hi, "note": note,
               "widened_scene_lo": wlo, "widened_scene_hi": whi,
               "p_exact": float(p100)}
        rows.append(row)
        if not note.startswith("random"):
            print(f"{note:70s} {mp.nstr(p100, 17)}")
    print(f"{len(rows)} cases; 60- vs 100-digit closed form worst relative difference {mp.nstr(worst, 3)}")
    about = ("p_exact (SPEC.md section 2) on anisotropic (1e3:1, 1:1e3) and flat scenes: the 32-term "
             "closed form summed in 100-digit mpmath (checked against 60 digits), made by "
             "scripts/metric_vectors_anisotropic.py. Flat scenes are widened to the documented minimum "
             "thickness (src/bvh/metric.rs), recorded as widened_scene_*; random cases are drawn toward "
             "nodes touching or near the scene boundary; the test passes scene_*/node_* to p_exact.")
    with open(OUT, "w") as f:
        f.write('{"about": ' + json.dumps(about) + ',\n "cases": [\n')
        f.write(",\n".join("  " + json.dumps(r) for r in rows))
        f.write("\n ]\n}\n")

if __name__ == "__main__":
    main()
