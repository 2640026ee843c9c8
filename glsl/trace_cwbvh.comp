#version 460
#ifdef WATERTIGHT_FP64
#extension GL_ARB_gpu_shader_fp64 : enable
#endif
// Traversal of compressed 8-wide trees (issue 18; Ylitie, Karras & Laine, HPG 2017): 80-byte nodes
// of 5 uvec4 words — src/layout.rs `GpuCwNode`: (origin xyz, exponents | imask << 24),
// (child_base, tri_base, meta 0-3, meta 4-7), then the quantized lower corners x, y, z and upper
// corners x, y, z, 8 bytes each. A child box is decoded as origin + q * 2^(e - 127) in f32 (exact
// product, one rounding: the conversion makes the decoded box contain the child's) and tested by
// the binary kernel's padded slab test (intersect.glsl) against (tmin, best t].
//
// Node groups (the paper's Algorithm 1, without its warp-level triangle postponing): a group is
// (inner children's base, hit bits 24..31 | the node's imask). An inner child in slot k hit sets bit
// 24 + (k ^ (7 ^ oct)), oct the ray's octant (bit 2: dir.x negative, bit 1: y, bit 0: z), so the
// highest bit (findMSB) is slot oct, the child the slot assignment placed first for such rays; a leaf
// hit sets its triangles' bits (unary count << offset, bits 0..23). The node's triangles are tested
// at once, highest bit first; then the node's inner child hit with the smallest entry t (the first
// slot of equals; Ylitie et al. take the octant order here too) is taken, the rest pushed (when not
// empty) onto a stack of CW_STACK_DEPTH groups (a push onto a full stack drops it and flags the ray),
// and the child's node visited (child_base + bitCount(imask below its slot)); a group popped from
// the stack gives its highest bit first. Step for step the CPU
// reference src/trace/cwbvh.rs: hits and counters (nodes visited, triangles tested) match per ray.
// Variants: _any (ANY_HIT), _fp64 (the watertight test's double fallback), _counters.
//
// @variant cw8
// @variant cw8_counters COUNTERS
// @variant cw8_fp64 WATERTIGHT_FP64
// @variant cw8_fp64_counters WATERTIGHT_FP64 COUNTERS
// @variant cw8_any ANY_HIT
// @variant cw8_any_counters ANY_HIT COUNTERS
// @variant cw8_any_fp64 ANY_HIT WATERTIGHT_FP64
// @variant cw8_any_fp64_counters ANY_HIT WATERTIGHT_FP64 COUNTERS
// Each also as NAME_split: nodes and triangles read through chunk accessors (split.glsl).
// @split
#extension GL_EXT_control_flow_attributes : enable
#include "intersect.glsl"

layout(local_size_x = WORKGROUP_SIZE) in;
layout(std430, set = 0, binding = 0) readonly buffer Nodes { uvec4 nodes[]; };
layout(std430, set = 0, binding = 1) readonly buffer Tris { vec4 tris[]; };
layout(std430, set = 0, binding = 2) readonly buffer Rays { vec4 rays[]; };
layout(std430, set = 0, binding = 3) writeonly buffer Hits { vec4 hits[]; };
layout(std430, set = 0, binding = 4) writeonly buffer Counters { uvec2 counters[]; };
// status[0]: rays whose stack overflowed; status[1]: lowest such ray index; status[2]: invalid rays;
// status[3]: traversals the device cut short (as in trace.comp, CUT: a traversal that ended by
// itself has an empty stack, no inner child left in `group` nor a nearest one, and tested every
// triangle it found).
layout(std430, set = 0, binding = 5) buffer Status { uint status[]; };
layout(push_constant) uniform Push { uint ray_count; } pc;
#define SPLIT_NODE_TYPE uvec4
#include "split.glsl"

#ifdef SPLIT
// The five words of node i (an element is one 80-byte node).
#define SPLIT_CW_WORDS(a) w0 = a[j]; w1 = a[j + 1u]; w2 = a[j + 2u]; w3 = a[j + 3u]; w4 = a[j + 4u];
void fetch_cw_node(uint i, out uvec4 w0, out uvec4 w1, out uvec4 w2, out uvec4 w3, out uvec4 w4) {
    uint c = i >> NODE_CHUNK_SHIFT;
    uint j = 5u * (i & ((1u << NODE_CHUNK_SHIFT) - 1u));
    SWITCH_NODES(c, SPLIT_CW_WORDS)
}
#endif

// Byte k (0..7) of the 8 bytes in (w.x, w.y), little-endian.
uint byte8(uvec2 w, uint k) {
    return ((k < 4u ? w.x : w.y) >> (8u * (k & 3u))) & 0xFFu;
}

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
        uint oct = (p.neg.x ? 4u : 0u) | (p.neg.y ? 2u : 0u) | (p.neg.z ? 1u : 0u);
        uint oct_inv = 7u ^ oct;
        uvec2 stack[CW_STACK_DEPTH];
        uint sp = 0u;
        uvec2 group = uvec2(0u, 0x80000000u);  // the root: base 0, rank 0 whatever the slot
        bool done = false;
        bool cut = false;  // a triangle loop left with triangles untested (CUT)
        uint nearest = 0u;  // 24 + rank of the last node's nearest inner child hit; 0: none
        while (!done) {
            uint bit = nearest;
            nearest = 0u;
            if (bit == 0u) {
                if ((group.y & 0xFF000000u) == 0u) {
                    if (sp == 0u) break;
                    sp--;
                    group = stack[sp];
                }
                bit = uint(findMSB(group.y));
            }
            group.y &= ~(1u << bit);
            if ((group.y & 0xFF000000u) != 0u) {
                if (sp < CW_STACK_DEPTH) {
                    stack[sp] = group;
                    sp++;
                } else {
                    overflow = true;
                }
            }
            uint slot = (bit - 24u) ^ oct_inv;
            uint below = group.y & 0xFFu & ((1u << slot) - 1u);
#ifdef SPLIT
            uvec4 w0, w1, w2, w3, w4;
            fetch_cw_node(group.x + uint(bitCount(below)), w0, w1, w2, w3, w4);
#else
            uint base = 5u * (group.x + uint(bitCount(below)));
            uvec4 w0 = nodes[base];
            uvec4 w1 = nodes[base + 1u];
            uvec4 w2 = nodes[base + 2u];
            uvec4 w3 = nodes[base + 3u];
            uvec4 w4 = nodes[base + 4u];
#endif
            nodes_visited++;
            vec3 org = uintBitsToFloat(w0.xyz);
            vec3 scale = uintBitsToFloat(uvec3(w0.w & 0xFFu, (w0.w >> 8u) & 0xFFu, (w0.w >> 16u) & 0xFFu) << 23u);
            // The near and far planes' bytes of each axis, chosen once per node by the ray's signs
            // (the slab test's per-axis choice, made for all 8 children at once).
            uvec2 nx = p.neg.x ? w3.zw : w2.xy;
            uvec2 fx = p.neg.x ? w2.xy : w3.zw;
            uvec2 ny = p.neg.y ? w4.xy : w2.zw;
            uvec2 fy = p.neg.y ? w2.zw : w4.xy;
            uvec2 nz = p.neg.z ? w4.zw : w3.xy;
            uvec2 fz = p.neg.z ? w3.xy : w4.zw;
            // An inner child's meta byte is 001 | 24 + slot, so (m >> 5) << (m & 31) is its bit; xor
            // with oct_inv (bits 0..2) puts it at 24 + (slot ^ oct_inv). A leaf's is its unary count
            // << its offset, not xored.
            uint hit_bits = 0u;
            float near_t = uintBitsToFloat(0x7F800000u);
            [[unroll]] for (uint k = 0u; k < 8u; ++k) {
                uint m = byte8(w1.zw, k);  // 0 for an empty slot, whose hit adds no bit
                vec3 qn = vec3(float(byte8(nx, k)), float(byte8(ny, k)), float(byte8(nz, k)));
                vec3 qf = vec3(float(byte8(fx, k)), float(byte8(fy, k)), float(byte8(fz, k)));
                precise vec3 pn = org + qn * scale;
                precise vec3 pf = org + qf * scale;
                bool inner = (m & 0x18u) == 0x18u;
                uint shift = (m & 31u) ^ (inner ? oct_inv : 0u);
                uint bits = (m >> 5u) << shift;
                float tn;
                bool hit = slab_hit_planes(p, pn, pf, r.tmin, best_t, tn);
                hit_bits |= hit ? bits : 0u;
                bool nearer = hit && inner && tn < near_t;
                near_t = nearer ? tn : near_t;
                nearest = nearer ? shift : nearest;
            }
            uint tri_bits = hit_bits & 0x00FFFFFFu;
            while (tri_bits != 0u) {
                uint b = uint(findMSB(tri_bits));
                tri_bits &= ~(1u << b);
                tris_tested++;
                FETCH_TRI(tri, w1.y + b);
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
            if (tri_bits != 0u && !done) cut = true;
            group = uvec2(w1.x, (hit_bits & 0xFF000000u) | (w0.w >> 24u));
        }
        if (!done && (sp > 0u || (group.y & 0xFF000000u) != 0u || nearest != 0u || cut)) {
            atomicAdd(status[3], 1u);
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

void main() {
    uint i = gl_GlobalInvocationID.y * (gl_NumWorkGroups.x * WORKGROUP_SIZE) + gl_GlobalInvocationID.x;
    if (i >= pc.ray_count) return;
    trace_ray(i);
}
