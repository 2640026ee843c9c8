// Ray/box and ray/triangle tests shared by the traversal kernels. The CPU reference (src/trace/)
// implements the same arithmetic in the same order.
#ifndef SIROH_INTERSECT_GLSL
#define SIROH_INTERSECT_GLSL
#include "layout.glsl"

// Per-ray constants: reciprocal direction for the slab test, and the shear of Woop, Benthin & Wald,
// "Watertight Ray/Triangle Intersection" (JCGT 2013): kz is the axis of largest |dir|, kx/ky the
// others (swapped when dir[kz] < 0 to keep the winding).
struct RayPre {
    vec3 org;
    vec3 dir;
    vec3 inv;
    int kx; int ky; int kz;
    float sx; float sy; float sz;
};

RayPre ray_pre(Ray r) {
    RayPre p;
    p.org = r.org;
    p.dir = r.dir;
    p.inv = vec3(1.0) / r.dir; // +-inf for +-0 components, as IEEE (and lavapipe) give
    vec3 ad = abs(r.dir);
    p.kz = (ad.x >= ad.y) ? ((ad.x >= ad.z) ? 0 : 2) : ((ad.y >= ad.z) ? 1 : 2);
    p.kx = (p.kz + 1) % 3;
    p.ky = (p.kx + 1) % 3;
    if (r.dir[p.kz] < 0.0) { int t = p.kx; p.kx = p.ky; p.ky = t; }
    p.sx = r.dir[p.kx] / r.dir[p.kz];
    p.sy = r.dir[p.ky] / r.dir[p.kz];
    p.sz = 1.0 / r.dir[p.kz];
    return p;
}

// A ray is traced only when every component is finite, |dir| > 0 and 0 <= tmin <= tmax (tmax may be
// +inf). Anything else is a clean miss without traversal: NaN/Inf rays cannot hang or hit.
bool ray_valid(Ray r) {
    bool finite = !any(isinf(r.org)) && !any(isnan(r.org)) && !any(isinf(r.dir)) && !any(isnan(r.dir));
    bool nonzero = any(notEqual(r.dir, vec3(0.0)));
    bool range = (r.tmin >= 0.0) && (r.tmin <= r.tmax) && !isinf(r.tmin);
    return finite && nonzero && range;
}

// 1 + 2*gamma(3), gamma(n) = n*eps/(1 - n*eps), eps = 2^-24: Ize, "Robust BVH Ray Traversal"
// (JCGT 2013) pads the exit distance by this factor so the float slab test never misses a box the
// exact ray enters.
const float SLAB_PAD = 1.0 + 2.0 * (3.0 * 5.9604645e-8) / (1.0 - 3.0 * 5.9604645e-8);

// Conservative slab test of the box [bmin, bmax] over [tmin, tmax]. Min/max are compare-and-select in
// an order that IGNORES an axis whose t is NaN (0 * inf: the origin on a slab plane with a zero
// direction component on that axis, which lies inside the closed slab). Returns the entry distance
// in tnear.
bool slab_hit(RayPre p, vec3 bmin, vec3 bmax, float tmin, float tmax, out float tnear) {
    precise vec3 t0 = (bmin - p.org) * p.inv;
    precise vec3 t1 = (bmax - p.org) * p.inv;
    float tn = tmin;
    float tf = tmax;
    for (int a = 0; a < 3; ++a) {
        // near = the smaller, far = the larger; when t0 is NaN both comparisons are false and the
        // NaN lands in `near` (ignored below) while `far` takes t1, and vice versa.
        float near = (t0[a] > t1[a]) ? t1[a] : t0[a];
        float far = (t0[a] > t1[a]) ? t0[a] : t1[a];
        tn = (near > tn) ? near : tn; // NaN near: comparison false, axis ignored
        tf = (far < tf) ? far : tf;   // NaN far: comparison false, axis ignored
    }
    tnear = tn;
    return tn <= tf * SLAB_PAD;
}

// Watertight ray/triangle test (Woop, Benthin & Wald 2013) without the double-precision fallback:
// edge functions that round to exactly 0 accept the hit on both sides of the edge, so a ray through
// a shared edge or vertex hits at least one triangle. `precise` stops the compiler from fusing the
// products into FMAs, keeping the arithmetic identical to the CPU reference.
bool hit_watertight(RayPre p, Tri tri, float tmin, float tmax, out float t, out float u, out float v) {
    precise vec3 A = tri.v0 - p.org;
    precise vec3 B = tri.v1 - p.org;
    precise vec3 C = tri.v2 - p.org;
    precise float ax = A[p.kx] - p.sx * A[p.kz];
    precise float ay = A[p.ky] - p.sy * A[p.kz];
    precise float bx = B[p.kx] - p.sx * B[p.kz];
    precise float by = B[p.ky] - p.sy * B[p.kz];
    precise float cx = C[p.kx] - p.sx * C[p.kz];
    precise float cy = C[p.ky] - p.sy * C[p.kz];
    precise float U = cx * by - cy * bx;
    precise float V = ax * cy - ay * cx;
    precise float W = bx * ay - by * ax;
    t = 0.0; u = 0.0; v = 0.0;
    if ((U < 0.0 || V < 0.0 || W < 0.0) && (U > 0.0 || V > 0.0 || W > 0.0)) return false;
    precise float det = U + V + W;
    if (det == 0.0) return false;
    precise float az = p.sz * A[p.kz];
    precise float bz = p.sz * B[p.kz];
    precise float cz = p.sz * C[p.kz];
    precise float T = U * az + V * bz + W * cz;
    precise float tt = T / det;
    if (!(tt >= tmin && tt <= tmax)) return false;
    t = tt;
    u = V / det; // weight of v1
    v = W / det; // weight of v2
    return true;
}

// Moller & Trumbore (1997), "Fast, Minimum Storage Ray/Triangle Intersection": measured against the
// watertight test only (it can leak through shared edges).
bool hit_moller_trumbore(RayPre p, Tri tri, float tmin, float tmax, out float t, out float u, out float v) {
    t = 0.0; u = 0.0; v = 0.0;
    vec3 e1 = tri.v1 - tri.v0;
    vec3 e2 = tri.v2 - tri.v0;
    vec3 pv = cross(p.dir, e2);
    float det = dot(e1, pv);
    if (det == 0.0) return false;
    float inv = 1.0 / det;
    vec3 s = p.org - tri.v0;
    float uu = dot(s, pv) * inv;
    if (uu < 0.0 || uu > 1.0) return false;
    vec3 q = cross(s, e1);
    float vv = dot(p.dir, q) * inv;
    if (vv < 0.0 || uu + vv > 1.0) return false;
    float tt = dot(e2, q) * inv;
    if (!(tt >= tmin && tt <= tmax)) return false;
    t = tt; u = uu; v = vv;
    return true;
}
#endif
