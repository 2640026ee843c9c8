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
    bvec3 neg; // sign bit of each direction component (true for -0 too)
    int kx; int ky; int kz;
    float sx; float sy; float sz;
};

RayPre ray_pre(Ray r) {
    RayPre p;
    p.org = r.org;
    p.dir = r.dir;
    p.inv = vec3(1.0) / r.dir; // +-inf for +-0 components, as IEEE (and lavapipe) give
    p.neg = bvec3((floatBitsToUint(r.dir.x) >> 31) != 0u, (floatBitsToUint(r.dir.y) >> 31) != 0u,
                  (floatBitsToUint(r.dir.z) >> 31) != 0u);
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

// A ray is traced only when its origin and direction are finite, the direction is not zero, and
// tmin <= tmax with neither NaN (either may be infinite). Anything else is a clean miss without
// traversal: NaN/Inf rays cannot hang or hit. (Same rule as trace::ray_is_valid.)
bool ray_valid(Ray r) {
    bool finite = !any(isinf(r.org)) && !any(isnan(r.org)) && !any(isinf(r.dir)) && !any(isnan(r.dir));
    bool nonzero = any(notEqual(r.dir, vec3(0.0)));
    bool range = !isnan(r.tmin) && !isnan(r.tmax) && r.tmin <= r.tmax;
    return finite && nonzero && range;
}

// 1 + 2*gamma(3), gamma(n) = n*eps/(1 - n*eps), eps = 2^-24: Ize, "Robust BVH Ray Traversal"
// (JCGT 2013) pads the exit distances by this factor so the float slab test never misses a box the
// exact ray enters. Bits from src/constants.rs, so CPU and GPU use the same float.
#ifdef SLAB_PAD_ULPS
// Accuracy study only: pad by SLAB_PAD_ULPS units in the last place of 1.0 instead (0 = no padding).
#define SLAB_PAD uintBitsToFloat(0x3F800000u + SLAB_PAD_ULPS)
#else
#define SLAB_PAD uintBitsToFloat(SLAB_PAD_BITS)
#endif

// Conservative slab test over [tmin, tmax] (Ize 2013, as in pbrt-v3) of the box whose near and far
// planes per axis (chosen by the direction's sign bit) are pnear and pfar: each axis's far distance is
// multiplied by SLAB_PAD (by 2 - SLAB_PAD where it is negative: padded up either way), and the running [tnear, tfar] is narrowed by compare-and-select, so a NaN
// from 0 * inf (the origin on a slab plane with a zero direction component, i.e. inside the closed
// slab) never replaces a bound. Returns the entry distance in tnear. Same as trace::RayPrep::slab.
bool slab_hit_planes(RayPre p, vec3 pnear, vec3 pfar, float tmin, float tmax, out float tnear) {
    float tn = tmin;
    float tf = tmax;
    for (int a = 0; a < 3; ++a) {
        precise float t0 = (pnear[a] - p.org[a]) * p.inv[a];
        precise float t1 = (pfar[a] - p.org[a]) * p.inv[a];
        // Padded up for a negative t too (a box behind the origin, tmin < 0): x (2 - pad) there.
        t1 = t1 * (t1 > 0.0 ? SLAB_PAD : 2.0 - SLAB_PAD);
        if (t0 > tn) tn = t0;
        if (t1 < tf) tf = t1;
    }
    tnear = tn;
    return tn <= tf;
}

// slab_hit_planes of the box [bmin, bmax], its planes chosen per axis (the compressed kernel
// chooses them once per node for all its children).
bool slab_hit(RayPre p, vec3 bmin, vec3 bmax, float tmin, float tmax, out float tnear) {
    bvec3 n = p.neg;
    vec3 pnear = vec3(n.x ? bmax.x : bmin.x, n.y ? bmax.y : bmin.y, n.z ? bmax.z : bmin.z);
    vec3 pfar = vec3(n.x ? bmin.x : bmax.x, n.y ? bmin.y : bmax.y, n.z ? bmin.z : bmax.z);
    return slab_hit_planes(p, pnear, pfar, tmin, tmax, tnear);
}

// True when the exact t of an accepted hit (computed t, already > tmin) is certainly > tmin despite
// the f32 rounding: (a) the exact ray crosses the triangle's interior (min|e| > de) and every vertex
// lies beyond tmin along the ray (min z > tmin + dz), or (b) t > tmin + dt. Same arithmetic, same
// order as trace::intersect::t_beyond_tmin_certified, whose comment derives the bounds. z is already
// scaled by Sz (a point on the ray has z = t); max_kz = max |(v_i - o)[kz]|; e = (U, V, W).
bool t_certified(vec3 x, vec3 y, vec3 z, float max_kz, float sx, float sy, vec3 e, float rcp, float t, float tmin) {
    const float g2 = uintBitsToFloat(GAMMA2_BITS);
    const float g3 = uintBitsToFloat(GAMMA3_BITS);
    const float g5 = uintBitsToFloat(GAMMA5_BITS);
    vec3 ax = abs(x), ay = abs(y), az = abs(z), ae = abs(e);
    float max_x = max(max(ax.x, ax.y), ax.z);
    float max_y = max(max(ay.x, ay.y), ay.z);
    float max_z = max(max(az.x, az.y), az.z);
    precise float dz = g3 * max_z;
    precise float dx = g5 * (max_x + abs(sx) * max_kz);
    precise float dy = g5 * (max_y + abs(sy) * max_kz);
    precise float de = 2.0 * (g2 * max_x * max_y + dy * max_x + dx * max_y);
    float min_e = min(min(ae.x, ae.y), ae.z);
    precise float tz = tmin + dz;
    if (min_e > de && min(min(z.x, z.y), z.z) > tz) return true;
    float max_e = max(max(ae.x, ae.y), ae.z);
    precise float dt = 3.0 * (g3 * max_e * max_z + 2.0 * de * max_z + dz * max_e) * abs(rcp);
    precise float tt = tmin + dt;
    return t > tt;
}

// Cross and dot products with every product and sum in the written order and no fused
// multiply-add (`precise`), so that the CPU reference (trace::RayPrep::moller_trumbore) computes
// the same bits.
vec3 cross_precise(vec3 a, vec3 b) {
    precise vec3 r = vec3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
    return r;
}
float dot_precise(vec3 a, vec3 b) {
    precise float r = a.x * b.x + a.y * b.y + a.z * b.z;
    return r;
}

// The hit distance of a ray that crosses the triangle, from its plane: t = n.(P - o) / n.d with P
// the vertex opposite the longest edge and n the cross product of that vertex's two edges (the
// two shortest: the best-conditioned normal of the triangle). The watertight test's own
// t = (U az + V bz + W cz) / det errs by ~u |v - o|^2 / (2 area) of the sheared triangle, which
// for a needle seen from afar is large (a 10000 x 1 strip from 5000 away: 1.5 units at t = 5556);
// this errs by ~u relative to the origin's distance from the plane. `t_ws` (the watertight t) is
// kept where the plane t is not finite (a normal that underflows). A, B, C are v0, v1, v2 minus
// the origin. Same arithmetic, same order as trace::intersect::plane_t.
struct Plane { vec3 p; vec3 q; vec3 n; vec3 P; float den; bool finite; };
float plane_t(Tri tri, vec3 A, vec3 B, vec3 C, vec3 dir, float t_ws, out Plane pl) {
    precise vec3 e0 = tri.v1 - tri.v0;
    precise vec3 e1 = tri.v2 - tri.v1;
    precise vec3 e2 = tri.v0 - tri.v2;
    float l0 = dot_precise(e0, e0);
    float l1 = dot_precise(e1, e1);
    float l2 = dot_precise(e2, e2);
    if (l0 >= l1 && l0 >= l2) {
        pl.p = e1; pl.q = e2; pl.P = C;
    } else if (l1 >= l2) {
        pl.p = e2; pl.q = e0; pl.P = A;
    } else {
        pl.p = e0; pl.q = e1; pl.P = B;
    }
    pl.n = cross_precise(pl.p, pl.q);
    precise float num = dot_precise(pl.n, pl.P);
    precise float den = dot_precise(pl.n, dir);
    pl.den = den;
    precise float tp = num / den;
    pl.finite = abs(tp) <= uintBitsToFloat(0x7F7FFFFFu);
    return pl.finite ? tp : t_ws;
}

// Certified beyond tmin from the plane (condition (c) of trace::intersect::plane_beyond), for the
// plane t `tp` that plane_t returned with `pl`: the error of n (edges, products) is at most g5 m
// with m the cross product of |p| and |q|, of num and den at most g5 (m + |n|).|P| and .|d|, so
// the exact t lies within dt of tp. Evaluated only where Woop's certification fails.
bool plane_beyond(Plane pl, vec3 dir, float tp, float tmin) {
    const float g2 = uintBitsToFloat(GAMMA2_BITS);
    const float g5 = uintBitsToFloat(GAMMA5_BITS);
    vec3 pa = abs(pl.p), qa = abs(pl.q);
    precise vec3 m = vec3(pa.y * qa.z + pa.z * qa.y, pa.z * qa.x + pa.x * qa.z, pa.x * qa.y + pa.y * qa.x);
    precise vec3 na = abs(pl.n) + m;
    precise float dnum = g5 * dot_precise(na, abs(pl.P));
    precise float dden = g5 * dot_precise(na, abs(dir));
    precise float slack = abs(pl.den) - dden;
    precise float dt = 2.0 * ((dnum + abs(tp) * dden) / slack + g2 * abs(tp));
    precise float floor_t = tp - dt;
    return pl.finite && slack > 0.0 && floor_t > tmin;
}

// Watertight ray/triangle test (Woop, Benthin & Wald 2013), no backface culling. When an edge function
// rounds to exactly 0 the paper recomputes the three in double precision: with WATERTIGHT_FP64 (devices
// with shaderFloat64) so do we, exactly as the CPU reference does; without it an exact 0 accepts the
// hit on both sides of the edge, which is still watertight. `precise` stops the compiler fusing
// products into FMAs, keeping the arithmetic identical to the CPU reference (trace::RayPrep::intersect).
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
#ifdef WATERTIGHT_FP64
    if (U == 0.0 || V == 0.0 || W == 0.0) {
        precise double dax = double(ax), day = double(ay), dbx = double(bx);
        precise double dby = double(by), dcx = double(cx), dcy = double(cy);
        U = float(dcx * dby - dcy * dbx);
        V = float(dax * dcy - day * dcx);
        W = float(dbx * day - dby * dax);
    }
#endif
    t = 0.0; u = 0.0; v = 0.0;
    if ((U < 0.0 || V < 0.0 || W < 0.0) && (U > 0.0 || V > 0.0 || W > 0.0)) return false;
    precise float det = U + V + W;
    if (det == 0.0) return false;
    precise float az = p.sz * A[p.kz];
    precise float bz = p.sz * B[p.kz];
    precise float cz = p.sz * C[p.kz];
    precise float T = U * az + V * bz + W * cz;
    precise float rcp = 1.0 / det;
    precise float tt = T * rcp;
    Plane pl;
    float tp = plane_t(tri, A, B, C, p.dir, tt, pl);
    // The ray interval is (tmin, tmax]: t = tmin (and t = -0 with tmin = 0) is a miss, and so is a
    // hit whose exact t is not certified beyond tmin (a surface touching the origin) by Woop's
    // bounds or by the plane's.
    if (!(tp > tmin && tp <= tmax)) return false;
    float max_kz = max(max(abs(A[p.kz]), abs(B[p.kz])), abs(C[p.kz]));
    if (!t_certified(vec3(ax, bx, cx), vec3(ay, by, cy), vec3(az, bz, cz), max_kz, p.sx, p.sy, vec3(U, V, W), rcp, tt, tmin)
        && !plane_beyond(pl, p.dir, tp, tmin)) return false;
    t = tp;
    u = V * rcp; // weight of v1 (the barycentrics stay the watertight test's: they place the hit on
                 // the triangle's plane whatever their error, see rays::hit_point_error)
    v = W * rcp; // weight of v2
    return true;
}

// Moller & Trumbore (1997), "Fast, Minimum Storage Ray/Triangle Intersection": measured against the
// watertight test only (it can leak through shared edges). `precise` throughout, like the
// watertight test, so that `siroh validate --kernel moller-trumbore` checks it against a CPU
// reference that computes the same bits.
bool hit_moller_trumbore(RayPre p, Tri tri, float tmin, float tmax, out float t, out float u, out float v) {
    t = 0.0; u = 0.0; v = 0.0;
    precise vec3 e1 = tri.v1 - tri.v0;
    precise vec3 e2 = tri.v2 - tri.v0;
    precise vec3 pv = cross_precise(p.dir, e2);
    precise float det = dot_precise(e1, pv);
    if (det == 0.0) return false;
    precise float inv = 1.0 / det;
    precise vec3 s = p.org - tri.v0;
    precise float uu = dot_precise(s, pv) * inv;
    if (uu < 0.0 || uu > 1.0) return false;
    precise vec3 q = cross_precise(s, e1);
    precise float vv = dot_precise(p.dir, q) * inv;
    if (vv < 0.0 || uu + vv > 1.0) return false;
    precise float tt = dot_precise(e2, q) * inv;
    if (!(tt > tmin && tt <= tmax)) return false; // the interval (tmin, tmax], uncertified
    
    t = tt; u = uu; v = vv;
    return true;
}
#endif
