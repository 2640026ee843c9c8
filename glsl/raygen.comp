#version 460
// Primary rays of a pinhole camera, one per pixel centre, row-major, row 0 at the top: the GPU port
// of rays::primary (src/rays/mod.rs), same formula in the same order. `normalize` may round
// differently from the CPU's, so validation reads these rays back rather than regenerating them.
#include "layout.glsl"

layout(local_size_x = WORKGROUP_SIZE) in;
layout(std430, set = 0, binding = 0) writeonly buffer Rays { vec4 rays[]; };
layout(push_constant) uniform Push {
    vec4 origin;   // xyz: eye position
    vec4 forward;  // xyz: unit view direction
    vec4 right;    // xyz: unit right; w: tan(vfov/2) * aspect
    vec4 up;       // xyz: unit up; w: tan(vfov/2)
    uint width;
    uint height;
} pc;

void main() {
    uint i = gl_GlobalInvocationID.y * (gl_NumWorkGroups.x * WORKGROUP_SIZE) + gl_GlobalInvocationID.x;
    if (i >= pc.width * pc.height) return;
    uint x = i % pc.width;
    uint y = i / pc.width;
    precise float sx = ((float(x) + 0.5) / float(pc.width) * 2.0 - 1.0) * pc.right.w;
    precise float sy = (1.0 - (float(y) + 0.5) / float(pc.height) * 2.0) * pc.up.w;
    precise vec3 d = pc.forward.xyz + pc.right.xyz * sx + pc.up.xyz * sy;
    vec3 dir = normalize(d);
    rays[2u * i] = vec4(pc.origin.xyz, 0.0);
    rays[2u * i + 1u] = vec4(dir, uintBitsToFloat(0x7F800000u)); // tmax = +inf
}
