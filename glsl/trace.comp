#version 460
#ifdef WATERTIGHT_FP64
#extension GL_ARB_gpu_shader_fp64 : enable
#endif
// BVH traversal in the style of Aila & Laine, "Understanding the Efficiency of Ray Traversal on
// GPUs" (HPG 2009): while-while over 64-byte nodes that hold both children's boxes, near child first,
// a fixed per-ray stack of STACK_DEPTH entries. One invocation per ray.
//
// Closest hit (default) returns (t, prim_id, u, v) with ties at equal t broken towards the lower
// primitive id, so the result does not depend on traversal order. ANY_HIT returns at the first hit
// found in (tmin, tmax] (occlusion). COUNTERS records per ray: inner nodes visited (each node whose
// two child boxes were tested) and triangles tested. MOLLER_TRUMBORE swaps the watertight test for
// Moller-Trumbore (only to measure speed against leaks). WATERTIGHT_FP64 adds the watertight test's
// double-precision fallback (needs shaderFloat64); the host picks it where the device has it. The
// algorithm, step for step, is the CPU reference's (src/trace/mod.rs).
//
// @variant counters COUNTERS
// @variant fp64 WATERTIGHT_FP64
// @variant fp64_counters WATERTIGHT_FP64 COUNTERS
// @variant mt MOLLER_TRUMBORE
// @variant mt_counters MOLLER_TRUMBORE COUNTERS
// @variant any ANY_HIT
// @variant any_counters ANY_HIT COUNTERS
// @variant any_fp64 ANY_HIT WATERTIGHT_FP64
// @variant any_fp64_counters ANY_HIT WATERTIGHT_FP64 COUNTERS
// @variant any_mt ANY_HIT MOLLER_TRUMBORE
// @variant any_mt_counters ANY_HIT MOLLER_TRUMBORE COUNTERS
// @variant pad0 SLAB_PAD_ULPS=0u
// @variant pad1 SLAB_PAD_ULPS=1u
// @variant pad2 SLAB_PAD_ULPS=2u
// @variant pad0_fp64 SLAB_PAD_ULPS=0u WATERTIGHT_FP64
// @variant pad1_fp64 SLAB_PAD_ULPS=1u WATERTIGHT_FP64
// @variant pad2_fp64 SLAB_PAD_ULPS=2u WATERTIGHT_FP64
#include "intersect.glsl"

layout(local_size_x = WORKGROUP_SIZE) in;
layout(std430, set = 0, binding = 0) readonly buffer Nodes { vec4 nodes[]; };
layout(std430, set = 0, binding = 1) readonly buffer Tris { vec4 tris[]; };
layout(std430, set = 0, binding = 2) readonly buffer Rays { vec4 rays[]; };
layout(std430, set = 0, binding = 3) writeonly buffer Hits { vec4 hits[]; };
// Per ray (nodes visited, triangles tested); written by COUNTERS variants only.
layout(std430, set = 0, binding = 4) writeonly buffer Counters { uvec2 counters[]; };
// status[0]: rays whose stack overflowed; status[1]: lowest such ray index (init 0xFFFFFFFF);
// status[2]: rays rejected as invalid (non-finite, zero direction, bad [tmin, tmax]).
layout(std430, set = 0, binding = 5) buffer Status { uint status[]; };
layout(push_constant) uniform Push { uint ray_count; } pc;

#ifdef MOLLER_TRUMBORE
#define HIT_TRIANGLE hit_moller_trumbore
#else
#define HIT_TRIANGLE hit_watertight
#endif

void main() {
    uint i = gl_GlobalInvocationID.y * (gl_NumWorkGroups.x * WORKGROUP_SIZE) + gl_GlobalInvocationID.x;
    if (i >= pc.ray_count) return;
    Ray r = decode_ray(rays[2u * i], rays[2u * i + 1u]);

    float best_t = r.tmax;
    uint best_prim = NO_HIT;
    float best_u = 0.0;
    float best_v = 0.0;
    uint nodes_visited = 0u;
    uint tris_tested = 0u;
    bool overflow = false;

    if (!ray_valid(r)) {
        atomicAdd(status[2], 1u);
    } else {
        RayPre p = ray_pre(r);
        // Stack entries: child link, leaf count, entry distance (closest hit skips entries that
        // start beyond the best hit found since they were pushed).
        uint stack_link[STACK_DEPTH];
        uint stack_count[STACK_DEPTH];
        float stack_t[STACK_DEPTH];
        uint sp = 0u;
        uint link = 0u;  // the root, always an inner node
        uint count = 0u;
        bool done = false;
        while (!done) {
            if ((link & LEAF_BIT) == 0u) {
                // Inner node: test both children, go to the nearer (the left at equal entry t), push
                // the other. A push onto a full stack drops that child and flags the ray.
                nodes_visited++;
                uint b = 4u * link;
                Node n = decode_node(nodes[b], nodes[b + 1u], nodes[b + 2u], nodes[b + 3u]);
                float tl, tr;
                bool hl = slab_hit(p, n.lmin, n.lmax, r.tmin, best_t, tl);
                bool hr = slab_hit(p, n.rmin, n.rmax, r.tmin, best_t, tr);
                if (hl && hr) {
                    bool right_first = tr < tl;
                    if (sp < STACK_DEPTH) {
                        stack_link[sp] = right_first ? n.llink : n.rlink;
                        stack_count[sp] = right_first ? n.lcount : n.rcount;
                        stack_t[sp] = right_first ? tl : tr;
                        sp++;
                    } else {
                        overflow = true;
                    }
                    link = right_first ? n.rlink : n.llink;
                    count = right_first ? n.rcount : n.lcount;
                    continue;
                } else if (hl) {
                    link = n.llink; count = n.lcount;
                    continue;
                } else if (hr) {
                    link = n.rlink; count = n.rcount;
                    continue;
                }
            } else {
                // Leaf: test its triangles in order.
                uint first = link & ~LEAF_BIT;
                for (uint k = 0u; k < count; ++k) {
                    tris_tested++;
                    uint tb = 3u * (first + k);
                    Tri tri = decode_tri(tris[tb], tris[tb + 1u], tris[tb + 2u]);
                    float t, u, v;
                    if (HIT_TRIANGLE(p, tri, r.tmin, best_t, t, u, v)) {
                        if (t < best_t || (t == best_t && tri.prim < best_prim)) {
                            best_t = t; best_prim = tri.prim; best_u = u; best_v = v;
#ifdef ANY_HIT
                            done = true;
                            break;
#endif
                        }
                    }
                }
                if (done) break;
            }
            // Pop the next entry that can still hold a hit.
            bool popped = false;
            while (sp > 0u) {
                sp--;
#ifdef ANY_HIT
                bool keep = true;
#else
                bool keep = stack_t[sp] <= best_t;
#endif
                if (keep) {
                    link = stack_link[sp]; count = stack_count[sp];
                    popped = true;
                    break;
                }
            }
            if (!popped) done = true;
        }
    }
    if (overflow) {
        atomicAdd(status[0], 1u);
        atomicMin(status[1], i);
    }
    hits[i] = encode_hit(best_prim == NO_HIT ? uintBitsToFloat(0x7F800000u) : best_t, best_prim, best_u, best_v);
#ifdef COUNTERS
    counters[i] = uvec2(nodes_visited, tris_tested);
#endif
}
