// Reading the traversal kernels' nodes and triangles, plain or split into chunks (issue 15 part 4).
// Include after the kernel's buffer declarations (`nodes`, `tris`). FETCH_NODE (the binary kernel's
// 64-byte nodes) exists when BINARY_NODES is defined; the wide kernels fetch their own layouts
// through SWITCH_NODES. SPLIT_NODE_TYPE is the node array's word type (default vec4).
//
// Without SPLIT: FETCH_NODE(n, i) and FETCH_TRI(t, i) are the plain array reads, exactly the code the
// kernels had before chunks existed. With SPLIT (the `_split` variants): an array larger than the
// device's maxStorageBufferRange is uploaded as chunks of 2^shift elements (the shifts are
// specialization constants 0 and 1, set by the host from the device's limit and the element size),
// chunk k > 0 bound at its own binding (siroh_split.glsl), and element i is read from chunk
// i >> shift at i & (2^shift - 1) through a switch with constant indices (no descriptor indexing).
// An element never straddles two chunks, so each fetch selects its chunk once.
#ifndef SIROH_SPLIT_FETCH_GLSL
#define SIROH_SPLIT_FETCH_GLSL
#ifdef SPLIT
#define SPLIT_NODES
#define SPLIT_TRIS
#ifndef SPLIT_NODE_TYPE
#define SPLIT_NODE_TYPE vec4
#endif
#include "siroh_split.glsl"

#define SPLIT_TRI_WORDS(a) w0 = a[j]; w1 = a[j + 1u]; w2 = a[j + 2u];
Tri fetch_tri(uint i) {
    uint c = i >> TRI_CHUNK_SHIFT;
    uint j = 3u * (i & ((1u << TRI_CHUNK_SHIFT) - 1u));
    vec4 w0, w1, w2;
    SWITCH_TRIS(c, SPLIT_TRI_WORDS)
    return decode_tri(w0, w1, w2);
}
#define FETCH_TRI(t, i) Tri t = fetch_tri(i)

#ifdef BINARY_NODES
#define SPLIT_NODE_WORDS4(a) w0 = a[j]; w1 = a[j + 1u]; w2 = a[j + 2u]; w3 = a[j + 3u];
// The binary kernel's 64-byte node (4 words).
Node fetch_node(uint i) {
    uint c = i >> NODE_CHUNK_SHIFT;
    uint j = 4u * (i & ((1u << NODE_CHUNK_SHIFT) - 1u));
    SPLIT_NODE_TYPE w0, w1, w2, w3;
    SWITCH_NODES(c, SPLIT_NODE_WORDS4)
    return decode_node(w0, w1, w2, w3);
}
#define FETCH_NODE(n, i) Node n = fetch_node(i)
#endif
#else
#define FETCH_TRI(t, i) uint tb = 3u * (i); Tri t = decode_tri(tris[tb], tris[tb + 1u], tris[tb + 2u])
#define FETCH_NODE(n, i) uint b = 4u * (i); Node n = decode_node(nodes[b], nodes[b + 1u], nodes[b + 2u], nodes[b + 3u])
#endif
#endif
