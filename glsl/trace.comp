#version 460
#ifdef WATERTIGHT_FP64
#extension GL_ARB_gpu_shader_fp64 : enable
#endif
// BVH traversal in the style of Aila & Laine, "Understanding the Efficiency of Ray Traversal on
// GPUs" (HPG 2009) over 64-byte nodes that hold both children's boxes, near child first, a fixed
// per-ray stack of STACK_DEPTH entries. The loop, by variant:
//   (default)     "if-if": one inner node or one leaf per pass of a single loop;
//   WHILE_WHILE   an inner loop over inner nodes until a leaf is reached, then a leaf loop;
//   SPECULATIVE   while-while where the first leaf reached is postponed and inner traversal goes
//                 on until a second leaf (or an empty stack); then both are tested (Aila & Laine's
//                 speculative traversal, per ray: no warp vote, so counters match the CPU's);
//   PERSISTENT    while-while in a fixed grid of workgroups whose invocations loop over the rays
//                 i, i + grid, i + 2 grid, ... (a static schedule). A dynamic fetch through an
//                 atomic counter (per invocation, or per workgroup through shared memory) was
//                 tried and lost rays on lavapipe (4-29 of 30,011 came back as misses, varying from
//                 run to run; tests/gpu_agreement.rs catches it). Retried 2026-12-19 with a count
//                 of the rays fetched (an extra status word): per invocation, every ray was fetched
//                 exactly once and the counter reset itself, yet some fetched rays came back as
//                 misses — the traversal loops inside the dynamic loop are mis-executed (Mesa
//                 22.3.6 llvmpipe), not a fetch lost; per workgroup (shared word between two
//                 barriers), one group of 64 never finished its fetches. The form with no loop
//                 around the traversal (one loop that fetches a ray when the invocation's ray is
//                 done, then runs one while-while round of it, as Aila & Laine's kernel) returned
//                 every hit right but other counters on 31 of 30,011 rays (nodes visited off by
//                 1-11 either way, triangles by 0-1): the per-ray stack is apparently not kept
//                 per invocation when invocations diverge over rays. Not kept either.
//                 2026-12-23: the same single loop with a static schedule (an invocation loads its
//                 next ray, i + grid, as soon as its ray is done) passes every per-ray check but is
//                 no faster on lavapipe than this static loop (`siroh kernels sibenik conference
//                 --rays diffuse`: +12.1 % against +12.1 %, +14.6 / +14.8, +16.0 / +16.2, +12.7 /
//                 +14.6 over if-if); with the fetch an atomicAdd executed by every invocation of
//                 the subgroup (adding 0 where the ray is live, a subgroupAll vote to leave the
//                 loop) every hit is right but 20 of 30,011 rays visit fewer nodes than the CPU
//                 (1-19 fewer, in clusters about 4,900 rays apart). Not kept.
// If-if, while-while and persistent visit the same nodes in the same order (trace::Traversal::
// Ordered); speculative is trace::Traversal::Speculative. One invocation per ray, except persistent.
//
// QUANTIZED reads the tree as 32-byte slots (src/qbvh.rs): each inner node's two child boxes as
// 8-bit offsets in its own frame, rounded outwards, the children in consecutive slots, a leaf
// child's slot holding its (first triangle, count) and its exact box, tested before its triangles;
// two 16-byte words per inner node instead of four, and two more per leaf. The same loops; the
// CPU reference (qbvh::QuantizedBvh::reference) traverses the tree with the decoded boxes and
// enters leaves through their exact boxes, so nodes and triangles per ray match it exactly.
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
// @variant ww WHILE_WHILE
// @variant ww_counters WHILE_WHILE COUNTERS
// @variant any_ww ANY_HIT WHILE_WHILE
// @variant any_ww_counters ANY_HIT WHILE_WHILE COUNTERS
// @variant spec SPECULATIVE
// @variant spec_counters SPECULATIVE COUNTERS
// @variant any_spec ANY_HIT SPECULATIVE
// @variant any_spec_counters ANY_HIT SPECULATIVE COUNTERS
// @variant pers PERSISTENT
// @variant pers_counters PERSISTENT COUNTERS
// @variant any_pers ANY_HIT PERSISTENT
// @variant any_pers_counters ANY_HIT PERSISTENT COUNTERS
// @variant q QUANTIZED
// @variant q_counters QUANTIZED COUNTERS
// @variant any_q ANY_HIT QUANTIZED
// @variant any_q_counters ANY_HIT QUANTIZED COUNTERS
// @variant q_ww QUANTIZED WHILE_WHILE
// @variant q_ww_counters QUANTIZED WHILE_WHILE COUNTERS
// @variant any_q_ww ANY_HIT QUANTIZED WHILE_WHILE
// @variant any_q_ww_counters ANY_HIT QUANTIZED WHILE_WHILE COUNTERS
// @variant q_pers QUANTIZED PERSISTENT
// @variant q_pers_counters QUANTIZED PERSISTENT COUNTERS
// @variant any_q_pers ANY_HIT QUANTIZED PERSISTENT
// @variant any_q_pers_counters ANY_HIT QUANTIZED PERSISTENT COUNTERS
// @variant pad0 SLAB_PAD_ULPS=0u
// @variant pad1 SLAB_PAD_ULPS=1u
// @variant pad2 SLAB_PAD_ULPS=2u
// @variant pad0_fp64 SLAB_PAD_ULPS=0u WATERTIGHT_FP64
// @variant pad1_fp64 SLAB_PAD_ULPS=1u WATERTIGHT_FP64
// @variant pad2_fp64 SLAB_PAD_ULPS=2u WATERTIGHT_FP64
//
// Every variant also exists as NAME_split (base: split), which reads nodes and triangles through
// chunk accessors (split.glsl): arrays larger than the device's maxStorageBufferRange are bound as
// up to MAX_CHUNKS descriptors each. Without SPLIT the code is the plain array access.
// @split
#include "intersect.glsl"

layout(local_size_x = WORKGROUP_SIZE) in;
layout(std430, set = 0, binding = 0) readonly buffer Nodes { vec4 nodes[]; };
layout(std430, set = 0, binding = 1) readonly buffer Tris { vec4 tris[]; };
layout(std430, set = 0, binding = 2) readonly buffer Rays { vec4 rays[]; };
layout(std430, set = 0, binding = 3) writeonly buffer Hits { vec4 hits[]; };
// Per ray (nodes visited, triangles tested); written by COUNTERS variants only.
layout(std430, set = 0, binding = 4) writeonly buffer Counters { uvec2 counters[]; };
// status[0]: rays whose stack overflowed; status[1]: lowest such ray index (init 0xFFFFFFFF);
// status[2]: rays rejected as invalid (non-finite, zero direction, bad (tmin, tmax]);
// status[3]: traversals the device cut short (CUT below).
//
// CUT: a device may end a shader's loops early — lavapipe (gallivm) leaves every loop of an
// invocation once their iterations together reach 65,535, at a loop's back edge — and the ray
// would come back as a silent miss with capped counters. The compilers cannot see that exit, so
// a flag set at the loops' own exits would be folded to true; instead the state after the loops
// is checked: a traversal that ended by itself has an empty stack and no node left (`has_cur`),
// or an any-hit answer, and every leaf loop ran to its count (`cut` records one that did not).
// Anything else is counted in status[3], which the host turns into an error.
layout(std430, set = 0, binding = 5) buffer Status { uint status[]; };
layout(push_constant) uniform Push { uint ray_count; } pc;
#define BINARY_NODES
#include "split.glsl"

#ifdef QUANTIZED
// Slot s's two words (src/qbvh.rs); with SPLIT through the node chunks (32-byte
// elements: the host specializes NODE_CHUNK_SHIFT for them).
#ifdef SPLIT
#define SPLIT_QWORDS(a) w0 = a[j]; w1 = a[j + 1u];
void fetch_qwords(uint s, out vec4 w0, out vec4 w1) {
    uint c = s >> NODE_CHUNK_SHIFT;
    uint j = 2u * (s & ((1u << NODE_CHUNK_SHIFT) - 1u));
    SWITCH_NODES(c, SPLIT_QWORDS)
}
#else
void fetch_qwords(uint s, out vec4 w0, out vec4 w1) { w0 = nodes[2u * s]; w1 = nodes[2u * s + 1u]; }
#endif
// The node of slot s as the exact layout's Node: decoded boxes (o + q * 2^e, the product exact),
// links to the child slots (LEAF_BIT on leaf records), counts 0 (a leaf's is in its record).
Node fetch_qnode(uint s) {
    vec4 w0, w1;
    fetch_qwords(s, w0, w1);
    Node n;
    uint base = floatBitsToUint(w0.w);
    uint first = base & 0x3FFFFFFFu;
    n.llink = first | ((base & 0x80000000u) != 0u ? LEAF_BIT : 0u);
    n.rlink = (first + 1u) | ((base & 0x40000000u) != 0u ? LEAF_BIT : 0u);
    n.lcount = 0u;
    n.rcount = 0u;
    uint e = floatBitsToUint(w1.x);
    vec3 sc = vec3(uintBitsToFloat((e & 0xFFu) << 23), uintBitsToFloat(((e >> 8) & 0xFFu) << 23),
                   uintBitsToFloat(((e >> 16) & 0xFFu) << 23));
    uvec3 q = floatBitsToUint(w1.yzw);
    vec3 llo = vec3(uvec3(q.x & 0xFFu, (q.x >> 8) & 0xFFu, (q.x >> 16) & 0xFFu));
    vec3 lhi = vec3(uvec3(q.x >> 24, q.y & 0xFFu, (q.y >> 8) & 0xFFu));
    vec3 rlo = vec3(uvec3((q.y >> 16) & 0xFFu, q.y >> 24, q.z & 0xFFu));
    vec3 rhi = vec3(uvec3((q.z >> 8) & 0xFFu, (q.z >> 16) & 0xFFu, q.z >> 24));
    precise vec3 lmin = w0.xyz + llo * sc;
    precise vec3 lmax = w0.xyz + lhi * sc;
    precise vec3 rmin = w0.xyz + rlo * sc;
    precise vec3 rmax = w0.xyz + rhi * sc;
    n.lmin = lmin; n.lmax = lmax; n.rmin = rmin; n.rmax = rmax;
    return n;
}
#undef FETCH_NODE
#define FETCH_NODE(n, i) Node n = fetch_qnode(i)
// A leaf link's triangles: from its record, none where the ray misses the leaf's exact box
// (within the best hit; the record's second word and rec.zw hold it).
#define LEAF_RANGE(leaf_link, leaf_count)                                                      \
    vec4 rec, rec1;                                                                            \
    fetch_qwords((leaf_link) & ~LEAF_BIT, rec, rec1);                                          \
    uint first = floatBitsToUint(rec.x);                                                       \
    float tleaf;                                                                               \
    uint lcount = slab_hit(p, vec3(rec.zw, rec1.x), rec1.yzw, r.tmin, best_t, tleaf)           \
        ? floatBitsToUint(rec.y) : 0u;
#else
#define LEAF_RANGE(leaf_link, leaf_count)                                                      \
    uint first = (leaf_link) & ~LEAF_BIT;                                                      \
    uint lcount = (leaf_count);
#endif

#ifdef MOLLER_TRUMBORE
#define HIT_TRIANGLE hit_moller_trumbore
#else
#define HIT_TRIANGLE hit_watertight
#endif

#if defined(PERSISTENT) && !defined(WHILE_WHILE)
#define WHILE_WHILE
#endif

// A pushed entry's leaf count: the quantized nodes keep it in the leaf's own slot (the link's
// count is 0 there), so their stack has no count array.
#ifdef QUANTIZED
#define PUSH_COUNT(c)
#define POPPED_COUNT() 0u
#else
#define PUSH_COUNT(c) stack_count[sp] = (c);
#define POPPED_COUNT() stack_count[sp]
#endif

// The three steps every loop is made of (trace::Walk::{inner, leaf, pop} on the CPU), as macros
// over trace_ray's locals: the stack arrays stay in place (a GLSL function would copy them).
// Inner node `link`: test both children, go to the nearer (the left at equal entry t), push the
// other (a push onto a full stack drops it and flags the ray); went = false when neither is hit.
#define VISIT_INNER()                                                                          \
    {                                                                                          \
        nodes_visited++;                                                                       \
        FETCH_NODE(n, link);                                                                   \
        float tl, tr;                                                                          \
        bool hl = slab_hit(p, n.lmin, n.lmax, r.tmin, best_t, tl);                             \
        bool hr = slab_hit(p, n.rmin, n.rmax, r.tmin, best_t, tr);                             \
        went = hl || hr;                                                                       \
        if (hl && hr) {                                                                        \
            bool right_first = tr < tl;                                                        \
            if (sp < STACK_DEPTH) {                                                            \
                stack_link[sp] = right_first ? n.llink : n.rlink;                              \
                PUSH_COUNT(right_first ? n.lcount : n.rcount)                                  \
                stack_t[sp] = right_first ? tl : tr;                                           \
                sp++;                                                                          \
            } else {                                                                           \
                overflow = true;                                                               \
            }                                                                                  \
            link = right_first ? n.rlink : n.llink;                                            \
            count = right_first ? n.rcount : n.lcount;                                         \
        } else if (hl) {                                                                       \
            link = n.llink; count = n.lcount;                                                  \
        } else if (hr) {                                                                       \
            link = n.rlink; count = n.rcount;                                                  \
        }                                                                                      \
    }

// Leaf (leaf_link, leaf_count): test its triangles in order; ANY_HIT sets done at the first hit.
#ifdef ANY_HIT
#define ANY_HIT_DONE() { done = true; break; }
#else
#define ANY_HIT_DONE() {}
#endif
#define TEST_LEAF(leaf_link, leaf_count)                                                       \
    {                                                                                          \
        LEAF_RANGE(leaf_link, leaf_count)                                                      \
        uint k = 0u;                                                                           \
        for (; k < lcount; ++k) {                                                              \
            tris_tested++;                                                                     \
            FETCH_TRI(tri, first + k);                                                         \
            float t, u, v;                                                                     \
            if (HIT_TRIANGLE(p, tri, r.tmin, best_t, t, u, v)) {                               \
                if (t < best_t || (t == best_t && tri.prim < best_prim)) {                     \
                    best_t = t; best_prim = tri.prim; best_u = u; best_v = v;                  \
                    ANY_HIT_DONE()                                                             \
                }                                                                              \
            }                                                                                  \
        }                                                                                      \
        if (k < lcount && !done) cut = true;                                                   \
    }

// Pop the next entry that can still hold a hit (closest hit skips entries that start beyond the
// best hit found since they were pushed); has_cur = false when the stack is empty.
#ifdef ANY_HIT
#define KEEP_ENTRY() true
#else
#define KEEP_ENTRY() (stack_t[sp] <= best_t)
#endif
#define POP()                                                                                  \
    {                                                                                          \
        has_cur = false;                                                                       \
        while (sp > 0u) {                                                                      \
            sp--;                                                                              \
            if (KEEP_ENTRY()) {                                                                \
                link = stack_link[sp]; count = POPPED_COUNT();                                 \
                has_cur = true;                                                                \
                break;                                                                         \
            }                                                                                  \
        }                                                                                      \
    }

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
        uint stack_link[STACK_DEPTH];
#ifndef QUANTIZED
        uint stack_count[STACK_DEPTH];
#endif
        float stack_t[STACK_DEPTH];
        uint sp = 0u;
        uint link = 0u;  // the root, always an inner node
        uint count = 0u;
        bool has_cur = true;  // link/count hold a node still to visit
        bool done = false;    // ANY_HIT answered
        bool went;
        bool cut = false;     // a leaf loop left before its count (CUT)
#if defined(SPECULATIVE)
        while (has_cur && !done) {
            // Inner phase: postpone the first leaf reached, stop at the second.
            bool have_post = false;
            uint post_link = 0u;
            uint post_count = 0u;
            while (has_cur) {
                if (!IS_LEAF(link)) {
                    VISIT_INNER();
                    if (!went) POP();
                } else if (!have_post) {
                    have_post = true; post_link = link; post_count = count;
                    POP();
                } else {
                    break;
                }
            }
            // Leaf phase: the postponed leaf, then the one reached (if any).
            if (have_post) TEST_LEAF(post_link, post_count);
            if (!done && has_cur) {
                TEST_LEAF(link, count);
                if (!done) POP();
            }
        }
#elif defined(WHILE_WHILE)
        while (has_cur && !done) {
            while (has_cur && !IS_LEAF(link)) {
                VISIT_INNER();
                if (!went) POP();
            }
            while (has_cur && IS_LEAF(link)) {
                TEST_LEAF(link, count);
                if (done) break;
                POP();
            }
        }
#else
        while (has_cur && !done) {
            if (!IS_LEAF(link)) {
                VISIT_INNER();
                if (went) continue;
            } else {
                TEST_LEAF(link, count);
                if (done) break;
            }
            POP();
        }
#endif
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

#ifdef PERSISTENT
void main() {
    uint stride = gl_NumWorkGroups.x * WORKGROUP_SIZE;
    uint i = gl_GlobalInvocationID.x;
    for (; i < pc.ray_count; i += stride) {
        trace_ray(i);
    }
    // The rays this invocation did not reach when its loop was cut short (CUT).
    if (i < pc.ray_count) atomicAdd(status[3], (pc.ray_count - i + stride - 1u) / stride);
}
#else
void main() {
    uint i = gl_GlobalInvocationID.y * (gl_NumWorkGroups.x * WORKGROUP_SIZE) + gl_GlobalInvocationID.x;
    if (i >= pc.ray_count) return;
    trace_ray(i);
}
#endif
