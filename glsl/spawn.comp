#version 460
// Secondary rays from the primary hit buffer, on the GPU: the port of rays::{shadow, diffuse, ao}
// (src/rays/mod.rs) with HitBuffer::from_hits' hit points, error bounds and geometric normals, the
// error-bound origin offset, and the PCG-hash RNG of rays::rng (Jarzynski & Olano 2020).
//
// Two passes over the primary rays (one invocation per pixel):
//   mode 0 (count): counts[i] = k if pixel i hit something, else 0 (k = rays per hit);
//   (the host runs the prefix-sum kernel over counts: counts[i] becomes the inclusive sum)
//   mode 1 (emit):  a hit pixel writes its k rays at [counts[i] - k, counts[i]), in pixel order as
//                   the CPU generator does, and the last pixel writes the total to total[0].
// The hit's index among the hits (the CPU's h) is (counts[i] - k) / k, so the random numbers of
// each ray match the CPU generator's; sqrt/sin/cos may round differently, so validation reads
// these rays back instead of regenerating them.
//
// The `split` variant reads the scene triangles through chunk accessors (arrays larger than the
// device's maxStorageBufferRange are bound as several descriptors; see split.glsl).
// @split
#include "layout.glsl"

layout(local_size_x = WORKGROUP_SIZE) in;
layout(std430, set = 0, binding = 0) readonly buffer Primary { vec4 primary[]; };
layout(std430, set = 0, binding = 1) readonly buffer Hits { vec4 hits[]; };
layout(std430, set = 0, binding = 2) readonly buffer SceneTris { vec4 scene_tris[]; };  // scene order
layout(std430, set = 0, binding = 3) buffer Counts { uint counts[]; };
layout(std430, set = 0, binding = 4) writeonly buffer Out { vec4 out_rays[]; };
layout(std430, set = 0, binding = 5) writeonly buffer Total { uint total[]; };
layout(push_constant) uniform Push {
    vec4 light;     // xyz: point light position
    vec4 box_min;   // xyz: scene box (interior, exterior)
    vec4 box_max;
    uint mode;      // 0 count, 1 emit
    uint kind;      // 0 shadow, 1 diffuse, 2 ao, 3 interior, 4 exterior
    uint n;         // primary rays
    uint k;         // rays per hit (1 for shadow and diffuse)
    uint seed;
    float max_dist; // ao tmax
    float shadow_fraction; // shadow tmax = fraction * distance to the light
} pc;

#ifdef SPLIT
#define SPLIT_SCENE_TRIS
#include "siroh_split.glsl"
#define SPLIT_SCENE_WORDS(a) w0 = a[j]; w1 = a[j + 1u]; w2 = a[j + 2u];
void fetch_scene_tri(uint i, out vec3 a, out vec3 b, out vec3 c) {
    uint k = i >> TRI_CHUNK_SHIFT;
    uint j = 3u * (i & ((1u << TRI_CHUNK_SHIFT) - 1u));
    vec4 w0, w1, w2;
    SWITCH_SCENE_TRIS(k, SPLIT_SCENE_WORDS)
    a = w0.xyz; b = w1.xyz; c = w2.xyz;
}
#endif

uint pcg_hash(uint x) {
    uint state = x * 747796405u + 2891336453u;
    uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

float random_f32(uint seed, uint index, uint dim) {
    return float(pcg_hash(pcg_hash(pcg_hash(seed) + index) + dim) >> 8u) * (1.0 / 16777216.0);
}

// rays::{hit_point_error, offset_ray_origin}: the hit point's f32 error bound
// gamma(6) * (|a| + |b - a| |u| + |c - a| |v|), the offset d = dot(|n|, err) along n, then one more
// float along n per component with n_i != 0 (pbrt-v4). The traversal's certified t rejects every
// hit on the source plane; this puts the exact origin on the right side of it.
float next_up(float x) {
    if (x == 0.0) return uintBitsToFloat(1u);
    return intBitsToFloat(floatBitsToInt(x) + (x > 0.0 ? 1 : -1));
}

vec3 offset_ray_origin(vec3 p, vec3 err, vec3 n) {
    float d = dot(abs(n), err);
    vec3 o = p + n * d;
    for (int i = 0; i < 3; ++i) {
        if (n[i] > 0.0) o[i] = next_up(o[i]);
        else if (n[i] < 0.0) o[i] = -next_up(-o[i]);
    }
    return o;
}

// Duff et al. 2017, "Building an Orthonormal Basis, Revisited".
void orthonormal_basis(vec3 n, out vec3 t, out vec3 b) {
    float s = ((floatBitsToUint(n.z) >> 31) == 0u) ? 1.0 : -1.0; // copysign(1, n.z)
    float a = -1.0 / (s + n.z);
    float bb = n.x * n.y * a;
    t = vec3(1.0 + s * n.x * n.x * a, s * bb, -s * n.x);
    b = vec3(bb, s + n.y * n.y * a, -n.y);
}

vec3 cosine_hemisphere(vec3 n, float u1, float u2) {
    float r = sqrt(u1);
    float phi = 6.2831855 * u2;
    vec3 t, b;
    orthonormal_basis(n, t, b);
    float z = sqrt(max(1.0 - u1, 0.0));
    return normalize(t * (r * cos(phi)) + b * (r * sin(phi)) + n * z);
}

// Archimedes: z uniform in [-1, 1] (rays::uniform_sphere).
vec3 uniform_sphere(float u1, float u2) {
    float z = 1.0 - 2.0 * u1;
    float r = sqrt(max(1.0 - z * z, 0.0));
    float phi = 6.2831855 * u2;
    return vec3(r * cos(phi), r * sin(phi), z);
}

// Interior (origins uniform in the box, directions uniform) and exterior (origins uniform on the
// box's bounding sphere, aimed at a uniform point in the box) rays: rays::{interior, exterior}.
void uniform_ray(uint i) {
    vec3 lo = pc.box_min.xyz;
    vec3 ext = pc.box_max.xyz - lo;
    vec3 o, d;
    if (pc.kind == 3u) {
        o = lo + ext * vec3(random_f32(pc.seed, i, 0u), random_f32(pc.seed, i, 1u), random_f32(pc.seed, i, 2u));
        d = uniform_sphere(random_f32(pc.seed, i, 3u), random_f32(pc.seed, i, 4u));
    } else {
        vec3 centre = (pc.box_min.xyz + pc.box_max.xyz) * 0.5;
        float radius = 0.5 * length(ext);
        o = centre + uniform_sphere(random_f32(pc.seed, i, 0u), random_f32(pc.seed, i, 1u)) * radius;
        vec3 target = lo + ext * vec3(random_f32(pc.seed, i, 2u), random_f32(pc.seed, i, 3u), random_f32(pc.seed, i, 4u));
        vec3 to = target - o;
        float len = length(to);
        d = len > 0.0 ? to / len : (length(o) > 0.0 ? -normalize(o) : vec3(0.0, 0.0, -1.0));
    }
    out_rays[2u * i] = vec4(o, 0.0);
    out_rays[2u * i + 1u] = vec4(d, uintBitsToFloat(0x7F800000u));
}

void main() {
    uint i = gl_GlobalInvocationID.y * (gl_NumWorkGroups.x * WORKGROUP_SIZE) + gl_GlobalInvocationID.x;
    if (i >= pc.n) return;
    if (pc.kind >= 3u) {
        if (i == pc.n - 1u) total[0] = pc.n;
        uniform_ray(i);
        return;
    }
    vec4 h = hits[i];
    uint prim = floatBitsToUint(h.y);
    bool hit = prim != NO_HIT && !isinf(h.x) && !isnan(h.x);
    if (pc.mode == 0u) {
        counts[i] = hit ? pc.k : 0u;
        return;
    }
    if (i == pc.n - 1u) total[0] = counts[i];
    if (!hit) return;
    uint first = counts[i] - pc.k;
    uint hit_index = first / pc.k;
#ifdef SPLIT
    vec3 a, b, c;
    fetch_scene_tri(prim, a, b, c);
#else
    vec3 a = scene_tris[3u * prim].xyz;
    vec3 b = scene_tris[3u * prim + 1u].xyz;
    vec3 c = scene_tris[3u * prim + 2u].xyz;
#endif
    vec3 incoming = primary[2u * i + 1u].xyz;
    vec3 p = a + (b - a) * h.z + (c - a) * h.w;
    vec3 err = (abs(a) + abs(b - a) * abs(h.z) + abs(c - a) * abs(h.w)) * uintBitsToFloat(GAMMA6_BITS);
    vec3 gn = cross(b - a, c - a);
    float len = length(gn);
    // As geom::unit_normal: where |gn|² overflows (edges above ~4e9: len = inf, and gn / len was
    // 0) or underflows, the normal scaled by its largest component first.
    float gm = max(max(abs(gn.x), abs(gn.y)), abs(gn.z));
    vec3 nrm = (len > 0.0 && !isinf(len)) ? gn / len
             : (gm > 0.0 && !isinf(gm)) ? normalize(gn / gm) : -normalize(incoming);
    if (dot(nrm, incoming) > 0.0) nrm = -nrm;
    vec3 o = offset_ray_origin(p, err, nrm);
    if (pc.kind == 0u) {
        vec3 to_light = pc.light.xyz - o;
        float dist = length(to_light);
        vec3 dir = dist > 0.0 ? to_light / dist : vec3(0.0, 1.0, 0.0);
        out_rays[2u * first] = vec4(o, 0.0);
        out_rays[2u * first + 1u] = vec4(dir, dist * pc.shadow_fraction);
        return;
    }
    float tmax = pc.kind == 1u ? uintBitsToFloat(0x7F800000u) : pc.max_dist;
    for (uint j = 0u; j < pc.k; ++j) {
        uint idx = pc.kind == 1u ? hit_index : hit_index * pc.k + j;
        vec3 dir = cosine_hemisphere(nrm, random_f32(pc.seed, idx, 0u), random_f32(pc.seed, idx, 1u));
        out_rays[2u * (first + j)] = vec4(o, 0.0);
        out_rays[2u * (first + j) + 1u] = vec4(dir, tmax);
    }
}
