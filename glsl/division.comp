#version 460
// Division probe: how this device rounds the divisions the traversal kernels make (1/dir for the
// slab test, dir[kx]/dir[kz] and 1/dir[kz] for the shear, 1/det): for each pair (a, b) it writes
// (1/b, a/b) computed exactly as those kernels do (OpFDiv). The host compares the bits with the
// CPU's correctly rounded results (gpu::rounding). Vulkan allows 2.5 ULP for division.
#include "siroh_constants.glsl"

layout(local_size_x = WORKGROUP_SIZE) in;
layout(std430, set = 0, binding = 0) readonly buffer Pairs { vec2 pairs[]; };
layout(std430, set = 0, binding = 1) writeonly buffer Out { vec2 outs[]; };
layout(push_constant) uniform Push { uint n; } pc;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.n) return;
    vec2 p = pairs[i];
    precise float r = 1.0 / p.y;
    precise float q = p.x / p.y;
    outs[i] = vec2(r, q);
}
