// Decoding of the host/GPU structs of src/layout.rs. Buffers are arrays of vec4 words; each struct is
// read as whole words and decoded here, so the byte layout is defined once (in Rust) and checked by the
// GPU round-trip test (glsl/layout_roundtrip.comp, tests/gpu_trace.rs).
#ifndef SIROH_LAYOUT_GLSL
#define SIROH_LAYOUT_GLSL
#include "siroh_constants.glsl"

// GpuNode: 4 x vec4 = (left_min, left_link) (left_max, right_link) (right_min, left_count)
//                     (right_max, right_count); links with LEAF_BIT are leaves.
struct Node {
    vec3 lmin; vec3 lmax; vec3 rmin; vec3 rmax;
    uint llink; uint rlink; uint lcount; uint rcount;
};

Node decode_node(vec4 w0, vec4 w1, vec4 w2, vec4 w3) {
    Node n;
    n.lmin = w0.xyz; n.llink = floatBitsToUint(w0.w);
    n.lmax = w1.xyz; n.rlink = floatBitsToUint(w1.w);
    n.rmin = w2.xyz; n.lcount = floatBitsToUint(w2.w);
    n.rmax = w3.xyz; n.rcount = floatBitsToUint(w3.w);
    return n;
}

// GpuTriangle: 3 x vec4 = (v0, prim_id) (v1, 0) (v2, 0).
struct Tri { vec3 v0; vec3 v1; vec3 v2; uint prim; };

Tri decode_tri(vec4 w0, vec4 w1, vec4 w2) {
    Tri t;
    t.v0 = w0.xyz; t.prim = floatBitsToUint(w0.w);
    t.v1 = w1.xyz; t.v2 = w2.xyz;
    return t;
}

// GpuRay: 2 x vec4 = (origin, tmin) (dir, tmax).
struct Ray { vec3 org; float tmin; vec3 dir; float tmax; };

Ray decode_ray(vec4 w0, vec4 w1) {
    Ray r;
    r.org = w0.xyz; r.tmin = w0.w;
    r.dir = w1.xyz; r.tmax = w1.w;
    return r;
}

// GpuHit: 1 x vec4 = (t, prim_id, u, v).
vec4 encode_hit(float t, uint prim, float u, float v) {
    return vec4(t, uintBitsToFloat(prim), u, v);
}
#endif
