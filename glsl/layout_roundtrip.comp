#version 460
// Reads nodes, triangles and rays through the decoders of layout.glsl and writes every decoded field
// back as raw words in the Rust field order; the host checks the bytes are unchanged.
#include "layout.glsl"

layout(local_size_x = WORKGROUP_SIZE) in;
layout(std430, set = 0, binding = 0) readonly buffer Nodes { vec4 nodes[]; };
layout(std430, set = 0, binding = 1) readonly buffer Tris { vec4 tris[]; };
layout(std430, set = 0, binding = 2) readonly buffer Rays { vec4 rays[]; };
layout(std430, set = 0, binding = 3) writeonly buffer Out { uint words[]; };
layout(push_constant) uniform Push { uint node_count; uint tri_count; uint ray_count; } pc;

void put3(inout uint o, vec3 v) {
    words[o] = floatBitsToUint(v.x); words[o + 1u] = floatBitsToUint(v.y); words[o + 2u] = floatBitsToUint(v.z);
    o += 3u;
}

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i < pc.node_count) {
        Node n = decode_node(nodes[4u * i], nodes[4u * i + 1u], nodes[4u * i + 2u], nodes[4u * i + 3u]);
        uint o = 16u * i;
        put3(o, n.lmin); words[o++] = n.llink;
        put3(o, n.lmax); words[o++] = n.rlink;
        put3(o, n.rmin); words[o++] = n.lcount;
        put3(o, n.rmax); words[o++] = n.rcount;
    }
    if (i < pc.tri_count) {
        Tri t = decode_tri(tris[3u * i], tris[3u * i + 1u], tris[3u * i + 2u]);
        uint o = 16u * pc.node_count + 12u * i;
        put3(o, t.v0); words[o++] = t.prim;
        put3(o, t.v1); words[o++] = 0u;
        put3(o, t.v2); words[o++] = 0u;
    }
    if (i < pc.ray_count) {
        Ray r = decode_ray(rays[2u * i], rays[2u * i + 1u]);
        uint o = 16u * pc.node_count + 12u * pc.tri_count + 8u * i;
        put3(o, r.org); words[o++] = floatBitsToUint(r.tmin);
        put3(o, r.dir); words[o++] = floatBitsToUint(r.tmax);
    }
}
