#version 460
// Inclusive prefix sum (wrapping u32 addition), one level of a hierarchical scan.
// mode 0: each workgroup scans its block of BLOCK elements in place and writes the block total to
//         sums[workgroup]. mode 1: adds the inclusive scan of the previous blocks' totals
//         (sums[workgroup - 1], already scanned) to every element of the block.
// The host recurses on `sums` until one block remains, then applies mode 1 level by level.
#include "siroh_constants.glsl"

#define PER_THREAD 4u
#define BLOCK (WORKGROUP_SIZE * PER_THREAD)

layout(local_size_x = WORKGROUP_SIZE) in;
layout(std430, set = 0, binding = 0) buffer Data { uint data[]; };
layout(std430, set = 0, binding = 1) buffer Sums { uint sums[]; };
layout(push_constant) uniform Push { uint n; uint mode; } pc;

shared uint partial[WORKGROUP_SIZE];

void main() {
    uint lid = gl_LocalInvocationID.x;
    uint group = gl_WorkGroupID.x;
    uint base = group * BLOCK + lid * PER_THREAD;
    if (pc.mode == 1u) {
        if (group == 0u) return;
        uint offset = sums[group - 1u];
        for (uint i = 0u; i < PER_THREAD; ++i) {
            if (base + i < pc.n) data[base + i] += offset;
        }
        return;
    }
    uint v[PER_THREAD];
    uint acc = 0u;
    for (uint i = 0u; i < PER_THREAD; ++i) {
        acc += (base + i < pc.n) ? data[base + i] : 0u;
        v[i] = acc;
    }
    partial[lid] = acc;
    barrier();
    // Hillis & Steele (1986) inclusive scan over the per-thread totals.
    for (uint off = 1u; off < WORKGROUP_SIZE; off <<= 1u) {
        uint t = (lid >= off) ? partial[lid - off] : 0u;
        barrier();
        partial[lid] += t;
        barrier();
    }
    uint prefix = (lid > 0u) ? partial[lid - 1u] : 0u;
    for (uint i = 0u; i < PER_THREAD; ++i) {
        if (base + i < pc.n) data[base + i] = v[i] + prefix;
    }
    if (lid == WORKGROUP_SIZE - 1u) sums[group] = partial[lid];
}
