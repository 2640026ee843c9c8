//! Scenes: OBJ files, manifests in `scenes/`, and built-in procedural scenes, each with a light and a
//! camera flight.
