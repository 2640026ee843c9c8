//! CPU reference traversal over the flattened tree, and the f64 brute-force reference.
