//! Ray generator tests: determinism, distribution properties, robust offsets far from the origin.

use glam::DVec3;

use super::*;

fn unit_box() -> Aabb {
    Aabb::new(Vec3::new(-2.0, 0.0, -1.0), Vec3::new(2.0, 1.0, 3.0))
}

#[test]
fn pcg_hash_reference_values() {
    // Reference values computed independently (Python, from the definition in `rng`'s docs): a
    // GLSL port must reproduce them.
    assert_eq!(rng::pcg_hash(0), 129_708_002);
    assert_eq!(rng::random_u32(7, 5, 3), 2_686_087_347);
    let a: Vec<u32> = (0..1000).map(|i| rng::random_u32(7, i, 3)).collect();
    let b: Vec<u32> = (0..1000).map(|i| rng::random_u32(7, i, 3)).collect();
    assert_eq!(a, b);
    let mean = (0..100_000)
        .map(|i| f64::from(rng::random_f32(1, i, 0)))
        .sum::<f64>()
        / 1e5;
    assert!((mean - 0.5).abs() < 0.005, "{mean}");
    assert!((0..100_000).all(|i| (0.0..1.0).contains(&rng::random_f32(3, i, 1))));
}

#[test]
fn ray_kind_parses_and_rejects_unknown_names() {
    for k in RayKind::ALL {
        assert_eq!(k.name().parse::<RayKind>(), Ok(k));
    }
    assert_eq!(
        RayKind::parse_list("primary, shadow,AO").unwrap(),
        vec![RayKind::Primary, RayKind::Shadow, RayKind::Ao]
    );
    let err = RayKind::parse_list("primary,glossy").unwrap_err();
    assert!(err.to_string().contains("`glossy`") && err.to_string().contains("interior"));
    // A file is only for commands that read one.
    assert!(RayKind::parse_list("file:x.bin").is_err());
    assert!("file".parse::<RayKind>().is_err());
}

#[test]
fn ray_selections_name_at_most_one_file() {
    let s = RaySelection::parse("primary, file:dumps/a b.npy ,ao").unwrap();
    assert_eq!(s.kinds, [RayKind::Primary, RayKind::File, RayKind::Ao]);
    assert_eq!(
        s.file.as_deref(),
        Some(std::path::Path::new("dumps/a b.npy"))
    );
    assert_eq!(
        RaySelection::parse("interior").unwrap(),
        RaySelection {
            kinds: vec![RayKind::Interior],
            file: None
        }
    );
    assert_eq!(RaySelection::parse("file:"), Err(SelectionError::NoPath));
    // A path with commas is taken whole where it names a file; otherwise the comma separates.
    let dir = std::env::temp_dir().join(format!("siroh-sel-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let odd = dir.join("ra ys,1,b.npy");
    std::fs::write(&odd, b"x").unwrap();
    let sel = RaySelection::parse(&format!("primary,file:{},shadow", odd.display())).unwrap();
    assert_eq!(sel.file.as_deref(), Some(odd.as_path()));
    assert_eq!(
        sel.kinds,
        [RayKind::Primary, RayKind::File, RayKind::Shadow]
    );
    let _ = std::fs::remove_dir_all(&dir);
    assert!(matches!(
        RaySelection::parse("file:a,file:b"),
        Err(SelectionError::Twice(_))
    ));
    assert!(matches!(
        RaySelection::parse("ao,ao"),
        Err(SelectionError::Twice(_))
    ));
    assert!(matches!(
        RaySelection::parse("primary,glossy"),
        Err(SelectionError::Unknown(_))
    ));
}

#[test]
fn primary_rays_are_row_major_y_down() {
    let cam = Camera {
        position: Vec3::new(1.0, 2.0, 3.0),
        look_at: Vec3::new(1.0, 2.0, -5.0),
        up: Vec3::Y,
        vfov_deg: 90.0,
    };
    let (w, h) = (9, 5);
    let rays = primary(&cam, w, h);
    assert_eq!(rays.len(), (w * h) as usize);
    assert!(rays
        .iter()
        .all(|r| r.origin == cam.position && (r.dir.length() - 1.0).abs() < 1e-6));
    // Centre pixel looks straight ahead; row 0 looks up, the last row down; column 0 left (-x).
    let centre = rays[(2 * w + 4) as usize].dir;
    assert!((centre - Vec3::NEG_Z).length() < 1e-6);
    assert!(rays[4].dir.y > 0.0 && rays[(4 * w + 4) as usize].dir.y < 0.0);
    assert!(rays[(2 * w) as usize].dir.x < 0.0);
    // Vertical field of view: the top pixel row's centre is half a pixel inside 45°.
    let top = rays[4].dir;
    let expected = (1.0 - 1.0 / h as f32).atan2(1.0);
    assert!((top.y.atan2(-top.z) - expected).abs() < 1e-5);
}

#[test]
fn interior_rays_start_inside_and_are_isotropic() {
    let b = unit_box();
    let rays = interior(&b, 50_000, 11);
    assert_eq!(rays, interior(&b, 50_000, 11));
    assert_ne!(rays[..10], interior(&b, 10, 12)[..]);
    assert!(rays
        .iter()
        .all(|r| b.contains_box(&Aabb::new(r.origin, r.origin))));
    assert!(rays.iter().all(|r| (r.dir.length() - 1.0).abs() < 1e-5));
    let mean_dir: DVec3 = rays.iter().map(|r| r.dir.as_dvec3()).sum::<DVec3>() / rays.len() as f64;
    assert!(mean_dir.length() < 0.02, "{mean_dir:?}");
    let mean_origin: DVec3 =
        rays.iter().map(|r| r.origin.as_dvec3()).sum::<DVec3>() / rays.len() as f64;
    assert!(
        (mean_origin - b.center().as_dvec3()).length() < 0.03,
        "{mean_origin:?}"
    );
    // Uniform on the sphere: each |component| has mean 1/2.
    let mean_abs_z = rays.iter().map(|r| f64::from(r.dir.z.abs())).sum::<f64>() / rays.len() as f64;
    assert!((mean_abs_z - 0.5).abs() < 0.01, "{mean_abs_z}");
}

/// Slab test in f64: does the ray's line segment meet the box?
fn hits_box(r: &Ray, b: &Aabb) -> bool {
    let (o, d) = (r.origin.as_dvec3(), r.dir.as_dvec3());
    let inv = d.recip();
    let t0 = (b.min.as_dvec3() - o) * inv;
    let t1 = (b.max.as_dvec3() - o) * inv;
    let tn = t0.min(t1).max_element().max(f64::from(r.tmin));
    let tf = t0.max(t1).min_element().min(f64::from(r.tmax));
    tn <= tf
}

#[test]
fn exterior_rays_start_on_the_sphere_and_enter_the_box() {
    let b = unit_box();
    let (c, radius) = bounding_sphere(&b);
    let rays = exterior(&b, 20_000, 5);
    assert_eq!(rays, exterior(&b, 20_000, 5));
    for r in &rays {
        assert!(((r.origin - c).length() - radius).abs() < radius * 1e-5);
        assert!((r.dir.length() - 1.0).abs() < 1e-5);
        assert!(hits_box(r, &b), "{r:?}");
    }
    let mean: DVec3 = rays
        .iter()
        .map(|r| (r.origin - c).as_dvec3())
        .sum::<DVec3>()
        / rays.len() as f64;
    assert!(mean.length() < radius as f64 * 0.03);
}

#[test]
fn cosine_hemisphere_has_mean_cosine_two_thirds() {
    for n in [
        Vec3::Z,
        Vec3::NEG_Z,
        Vec3::new(0.3, -0.5, 0.8).normalize(),
        Vec3::NEG_Y,
    ] {
        let count = 50_000;
        let mut sum = 0.0f64;
        for i in 0..count {
            let d = cosine_hemisphere(n, rng::random_f32(9, i, 0), rng::random_f32(9, i, 1));
            let c = d.dot(n);
            assert!(c >= -1e-6 && (d.length() - 1.0).abs() < 1e-5);
            sum += f64::from(c);
        }
        let mean = sum / f64::from(count);
        assert!((mean - 2.0 / 3.0).abs() < 0.005, "{n:?}: {mean}");
    }
    for n in [
        Vec3::Z,
        Vec3::NEG_Z,
        Vec3::X,
        Vec3::new(1.0, 2.0, -3.0).normalize(),
    ] {
        let (t, b) = orthonormal_basis(n);
        assert!(t.dot(n).abs() < 1e-6 && b.dot(n).abs() < 1e-6 && t.dot(b).abs() < 1e-6);
        assert!((t.length() - 1.0).abs() < 1e-6 && (b.length() - 1.0).abs() < 1e-6);
    }
}

/// Signed distance (f64) of `p` from the plane of `tri`, positive on the side of `n`.
fn signed_distance(tri: &Triangle, n: Vec3, p: Vec3) -> f64 {
    let a = tri.v[0].as_dvec3();
    let normal = (tri.v[1].as_dvec3() - a)
        .cross(tri.v[2].as_dvec3() - a)
        .normalize();
    let normal = if normal.dot(n.as_dvec3()) < 0.0 {
        -normal
    } else {
        normal
    };
    (p.as_dvec3() - a).dot(normal)
}

#[test]
fn offsets_leave_the_surface_on_the_right_side_at_any_scale() {
    for (scale, seed) in [(1e-3f32, 1u32), (1.0, 2), (1e5, 3), (1e6, 4), (1e7, 5)] {
        let mut worst = f64::INFINITY;
        for i in 0..2000u32 {
            let r = |d: u32| rng::random_f32(seed, i, d) * 2.0 - 1.0;
            let centre = Vec3::new(r(0), r(1), r(2)) * scale;
            let size = scale.max(1.0) * 0.01 + 0.5;
            let tri = Triangle::new(
                centre + Vec3::new(r(3), r(4), r(5)) * size,
                centre + Vec3::new(r(6), r(7), r(8)) * size,
                centre + Vec3::new(r(9), r(10), r(11)) * size,
            );
            if tri.area() < 1e-6 * f64::from(size * size) {
                continue;
            }
            // A point on the triangle computed in f32 from barycentrics, as a hit would be.
            let (u, v) = (
                rng::random_f32(seed, i, 12) * 0.5,
                rng::random_f32(seed, i, 13) * 0.5,
            );
            let [a, b, c] = tri.v;
            let p = a + (b - a) * u + (c - a) * v;
            for side in [1.0f32, -1.0] {
                let n = tri.normal().normalize() * side;
                let hits = SurfaceHits {
                    points: &[p],
                    errors: &[hit_point_error(&tri.v, u, v)],
                    normals: &[tri.normal()],
                    incoming: &[-n],
                };
                // The incoming ray arrives against `n`, so the spawned origin must be on `n`'s side.
                let rays = diffuse(&hits, 1);
                let d = signed_distance(&tri, n, rays[0].origin);
                let before = signed_distance(&tri, n, p);
                assert!(
                    d > 0.0 && d > before,
                    "scale {scale}: {d} (was {before}) for {tri:?}"
                );
                worst = worst.min(d);
            }
        }
        assert!(worst > 0.0, "scale {scale}");
    }
}

#[test]
fn secondary_rays_from_hits() {
    // A floor quad at y = 0 seen from above; hits from a hand-made primary buffer.
    let tris = [
        Triangle::new(
            Vec3::new(-1.0, 0.0, -1.0),
            Vec3::new(1.0, 0.0, -1.0),
            Vec3::new(1.0, 0.0, 1.0),
        ),
        Triangle::new(
            Vec3::new(-1.0, 0.0, -1.0),
            Vec3::new(1.0, 0.0, 1.0),
            Vec3::new(-1.0, 0.0, 1.0),
        ),
    ];
    let rays = vec![
        Ray::new(Vec3::new(0.5, 2.0, -0.2), Vec3::NEG_Y, 0.0, f32::INFINITY),
        Ray::new(Vec3::new(0.0, 2.0, 0.0), Vec3::Y, 0.0, f32::INFINITY),
        Ray::new(Vec3::new(-0.5, 2.0, 0.5), Vec3::NEG_Y, 0.0, f32::INFINITY),
    ];
    let hits = [
        GpuHit {
            t: 2.0,
            prim_id: 0,
            u: 0.25,
            v: 0.4,
        },
        GpuHit {
            t: f32::INFINITY,
            prim_id: NO_HIT,
            u: 0.0,
            v: 0.0,
        },
        GpuHit {
            t: 2.0,
            prim_id: 1,
            u: 0.1,
            v: 0.6,
        },
    ];
    let buf = HitBuffer::from_hits(&rays, &hits, &tris);
    assert_eq!(buf.source, vec![0, 2]);
    let sh = buf.as_hits();
    let light = PointLight {
        position: Vec3::new(0.0, 3.0, 0.0),
        intensity: 1.0,
    };
    for r in shadow(&sh, &light) {
        assert!(r.origin.y > 0.0);
        let dist = (light.position - r.origin).length();
        assert!(r.tmax < dist && r.tmax > dist * 0.999);
        assert!((r.origin + r.dir * dist - light.position).length() < 1e-5);
    }
    let k = 16;
    let ao_rays = ao(&sh, k, 0.5, 3);
    assert_eq!(ao_rays.len(), 2 * k as usize);
    assert_eq!(ao_rays, ao(&sh, k, 0.5, 3));
    assert!(ao_rays
        .iter()
        .all(|r| r.origin.y > 0.0 && r.dir.y >= 0.0 && r.tmax == 0.5));
    let d = diffuse(&sh, 3);
    assert_eq!(d.len(), 2);
    assert!(d.iter().all(|r| r.dir.y >= 0.0 && r.tmax == f32::INFINITY));
    assert!(default_ao_distance(&unit_box()) > 0.0);
}

#[test]
fn empty_box_gives_no_rays() {
    assert!(interior(&Aabb::EMPTY, 10, 1).is_empty());
    assert!(exterior(&Aabb::EMPTY, 10, 1).is_empty());
    // A flat box still works: origins on the plane, directions unit.
    let flat = Aabb::new(Vec3::ZERO, Vec3::new(1.0, 0.0, 1.0));
    assert!(interior(&flat, 100, 1)
        .iter()
        .all(|r| r.origin.y == 0.0 && r.dir.is_finite()));
    assert!(exterior(&flat, 100, 1)
        .iter()
        .all(|r| r.origin.is_finite() && r.dir.is_normalized()));
}

#[test]
fn gpu_ray_round_trip() {
    let r = Ray::new(
        Vec3::new(1.0, -2.0, 3.0),
        Vec3::new(0.0, -0.0, 1.0),
        0.5,
        7.0,
    );
    let g: GpuRay = r.into();
    assert_eq!(Ray::from(g), r);
    assert_eq!(to_gpu(&[r])[0], g);
}
