//! Closed test meshes for the numerical-stability studies: a jittered icosphere whose vertices are
//! shared between triangles, so it is watertight in exact arithmetic and every ray from inside must
//! hit it; any miss is a leak of the ray/triangle test.

use glam::Vec3;

use crate::geom::Triangle;
use crate::rays::rng::random_f32;

/// A closed icosphere of `20·4^subdiv` triangles around `center`, each vertex moved radially by a
/// factor in `[1 − jitter, 1 + jitter]` (seeded). Vertices are shared exactly between neighbours.
pub fn jittered_sphere(
    subdiv: u32,
    jitter: f32,
    seed: u32,
    center: Vec3,
    radius: f32,
) -> Vec<Triangle> {
    let t = (1.0 + 5.0f32.sqrt()) / 2.0;
    let mut verts: Vec<Vec3> = [
        (-1.0, t, 0.0),
        (1.0, t, 0.0),
        (-1.0, -t, 0.0),
        (1.0, -t, 0.0),
        (0.0, -1.0, t),
        (0.0, 1.0, t),
        (0.0, -1.0, -t),
        (0.0, 1.0, -t),
        (t, 0.0, -1.0),
        (t, 0.0, 1.0),
        (-t, 0.0, -1.0),
        (-t, 0.0, 1.0),
    ]
    .iter()
    .map(|&(x, y, z)| Vec3::new(x, y, z).normalize())
    .collect();
    let mut faces: Vec<[usize; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..subdiv {
        let mut mid = std::collections::HashMap::new();
        let mut midpoint = |a: usize, b: usize, verts: &mut Vec<Vec3>| -> usize {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                verts.push(((verts[a] + verts[b]) * 0.5).normalize());
                verts.len() - 1
            })
        };
        let mut next = Vec::with_capacity(faces.len() * 4);
        for [a, b, c] in faces {
            let (ab, bc, ca) = (
                midpoint(a, b, &mut verts),
                midpoint(b, c, &mut verts),
                midpoint(c, a, &mut verts),
            );
            next.extend_from_slice(&[[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        faces = next;
    }
    let placed: Vec<Vec3> = verts
        .iter()
        .enumerate()
        .map(|(i, v)| {
            center + *v * radius * (1.0 + jitter * (2.0 * random_f32(seed, i as u32, 0) - 1.0))
        })
        .collect();
    faces
        .iter()
        .map(|&[a, b, c]| Triangle::new(placed[a], placed[b], placed[c]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sphere_is_closed_with_shared_vertices() {
        let tris = jittered_sphere(2, 0.2, 7, Vec3::new(1.0, 2.0, 3.0), 5.0);
        assert_eq!(tris.len(), 20 * 16);
        // Closed: every edge (as an unordered pair of exact vertex positions) is used twice.
        let mut edges = std::collections::HashMap::new();
        for t in &tris {
            for k in 0..3 {
                let (a, b) = (
                    t.v[k].to_array().map(f32::to_bits),
                    t.v[(k + 1) % 3].to_array().map(f32::to_bits),
                );
                *edges
                    .entry(if a < b { (a, b) } else { (b, a) })
                    .or_insert(0) += 1;
            }
        }
        assert!(
            edges.values().all(|&n| n == 2),
            "an edge is not shared by exactly two triangles"
        );
        assert!(tris.iter().all(|t| t.area() > 0.0));
    }
}
