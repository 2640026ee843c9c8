#version 460
#ifdef WATERTIGHT_FP64
#extension GL_ARB_gpu_shader_fp64 : enable
#endif
// Traversal of wide trees (issue 18): nodes of WIDTH child slots, each slot two words
// (child box min, link) (child box max, count) — src/layout.rs `GpuWideNode` — with the binary
// kernel's slab and watertight tests (intersect.glsl), tie rule and counters. A visited node tests
// every slot's box against (tmin, best t]; the children hit are ordered by entry t (ties: slot
// order) by insertion sort, the nearest taken next, the others pushed farthest first onto a stack
// of WIDE_STACK entries (a push onto a full stack drops the entry and flags the ray). A popped entry
// whose entry t lies beyond the best hit is skipped (closest hit). Step for step the CPU reference
// src/trace/wide.rs, so hits and counters (wide nodes visited, triangles tested) match per ray.
// Empty slots hold the empty box (min = +inf, max = -inf), which every slab test misses.
// Variants: w4 / w8 (WIDTH), _any (ANY_HIT), _fp64 (the watertight test's double-precision
// fallback, as the CPU reference always does; devices with shaderFloat64), _counters.
//
// @variant w4 WIDTH=4
// @variant w4_counters WIDTH=4 COUNTERS
// @variant w4_fp64 WIDTH=4 WATERTIGHT_FP64
// @variant w4_fp64_counters WIDTH=4 WATERTIGHT_FP64 COUNTERS
// @variant w4_any WIDTH=4 ANY_HIT
// @variant w4_any_counters WIDTH=4 ANY_HIT COUNTERS
// @variant w4_any_fp64 WIDTH=4 ANY_HIT WATERTIGHT_FP64
// @variant w4_any_fp64_counters WIDTH=4 ANY_HIT WATERTIGHT_FP64 COUNTERS
// @variant w8 WIDTH=8
// @variant w8_counters WIDTH=8 COUNTERS
// @variant w8_fp64 WIDTH=8 WATERTIGHT_FP64
// @variant w8_fp64_counters WIDTH=8 WATERTIGHT_FP64 COUNTERS
// @variant w8_any WIDTH=8 ANY_HIT
// @variant w8_any_counters WIDTH=8 ANY_HIT COUNTERS
// @variant w8_any_fp64 WIDTH=8 ANY_HIT WATERTIGHT_FP64
// @variant w8_any_fp64_counters WIDTH=8 ANY_HIT WATERTIGHT_FP64 COUNTERS
// Each also as NAME_split: nodes (per slot) and triangles read through chunk accessors (split.glsl).
// @split
#include "intersect.glsl"

#ifndef WIDTH
#define WIDTH 4
#endif
#define WIDE_STACK 128

layout(local_size_x = WORKGROUP_SIZE) in;
layout(std430, set = 0, binding = 0) readonly buffer Nodes { vec4 nodes[]; };
layout(std430, set = 0, binding = 1) readonly buffer Tris { vec4 tris[]; };
layout(std430, set = 0, binding = 2) readonly buffer Rays { vec4 rays[]; };
layout(std430, set = 0, binding = 3) writeonly buffer Hits { vec4 hits[]; };
layout(std430, set = 0, binding = 4) writeonly buffer Counters { uvec2 counters[]; };
// status[0]: rays whose stack overflowed; status[1]: lowest such ray index; status[2]: invalid rays;
// status[3]: traversals the device cut short (as in trace.comp, CUT).
layout(std430, set = 0, binding = 5) buffer Status { uint status[]; };
layout(push_constant) uniform Push { uint ray_count; } pc;
#include "split.glsl"

// Slot k of node `link`: (child box min, link) (child box max, count). Split: the slot's global
// index WIDTH * link + k selects the chunk (an element is one 32-byte slot).
#ifdef SPLIT
#define SPLIT_SLOT_WORDS(a) lo = a[j]; hi = a[j + 1u];
void fetch_slot(uint s, out vec4 lo, out vec4 hi) {
    uint c = s >> NODE_CHUNK_SHIFT;
    uint j = 2u * (s & ((1u << NODE_CHUNK_SHIFT) - 1u));
    SWITCH_NODES(c, SPLIT_SLOT_WORDS)
}
#define FETCH_SLOT(lo, hi, k) vec4 lo, hi; fetch_slot(WIDTH * link + (k), lo, hi)
#else
#define FETCH_SLOT(lo, hi, k) vec4 lo = nodes[base + 2u * (k)]; vec4 hi = nodes[base + 2u * (k) + 1u]
#endif

#define IS_LEAF(l) (((l) & LEAF_BIT) != 0u)

void trace_ray(uint i) {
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
        uint stack_link[WIDE_STACK];
        uint stack_count[WIDE_STACK];
        float stack_t[WIDE_STACK];
        uint sp = 0u;
        uint link = 0u;  // the root, always a node
        uint count = 0u;
        bool has_cur = true;
        bool done = false;
        bool cut = false;  // a child or leaf loop left before its end (trace.comp, CUT)
        while (has_cur && !done) {
            has_cur = false;
            if (!IS_LEAF(link)) {
                nodes_visited++;
#ifndef SPLIT
                uint base = 2u * WIDTH * link;
#endif
                // The children hit, by entry t (insertion sort, stable).
                float ht[WIDTH];
                uint hl[WIDTH];
                uint hc[WIDTH];
                uint n = 0u;
                uint k = 0u;
                for (; k < WIDTH; ++k) {
                    FETCH_SLOT(lo, hi, k);
                    float t;
                    if (slab_hit(p, lo.xyz, hi.xyz, r.tmin, best_t, t)) {
                        uint j = n;
                        while (j > 0u && ht[j - 1u] > t) {
                            ht[j] = ht[j - 1u]; hl[j] = hl[j - 1u]; hc[j] = hc[j - 1u];
                            j--;
                        }
                        ht[j] = t;
                        hl[j] = floatBitsToUint(lo.w);
                        hc[j] = floatBitsToUint(hi.w);
                        n++;
                    }
                }
                if (k < WIDTH) cut = true;
                if (n > 0u) {
                    for (uint j = n - 1u; j > 0u; --j) {
                        if (sp < WIDE_STACK) {
                            stack_link[sp] = hl[j]; stack_count[sp] = hc[j]; stack_t[sp] = ht[j];
                            sp++;
                        } else {
                            overflow = true;
                        }
                    }
                    link = hl[0]; count = hc[0];
                    has_cur = true;
                    continue;
                }
            } else {
                uint first = link & ~LEAF_BIT;
                uint k = 0u;
                for (; k < count; ++k) {
                    tris_tested++;
                    FETCH_TRI(tri, first + k);
                    float t, u, v;
                    if (hit_watertight(p, tri, r.tmin, best_t, t, u, v)) {
                        if (t < best_t || (t == best_t && tri.prim < best_prim)) {
                            best_t = t; best_prim = tri.prim; best_u = u; best_v = v;
#ifdef ANY_HIT
                            done = true;
                            break;
#endif
                        }
                    }
                }
                if (k < count && !done) cut = true;
                if (done) break;
            }
            while (sp > 0u) {
                sp--;
#ifdef ANY_HIT
                bool keep = true;
#else
                bool keep = stack_t[sp] <= best_t;
#endif
                if (keep) {
                    link = stack_link[sp]; count = stack_count[sp];
                    has_cur = true;
                    break;
                }
            }
        }
        if (!done && (has_cur || sp > 0u || cut)) atomicAdd(status[3], 1u);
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

void main() {
    uint i = gl_GlobalInvocationID.y * (gl_NumWorkGroups.x * WORKGROUP_SIZE) + gl_GlobalInvocationID.x;
    if (i >= pc.ray_count) return;
    trace_ray(i);
}
