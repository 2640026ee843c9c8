//! A throwaway OBJ reader for the BVH tests and benchmark (`v` and `f` lines, fan triangulation,
//! negative indices), until the scene module lands. Scenes are found through `$SIROH_SCENE_DIR`.

use std::path::PathBuf;

use glam::Vec3;
use siroh::geom::Triangle;

/// The OBJ file of a bundled scene by folder name, under `$SIROH_SCENE_DIR`.
pub fn scene_path(name: &str) -> Result<PathBuf, String> {
    let dir = std::env::var("SIROH_SCENE_DIR")
        .map_err(|_| "SIROH_SCENE_DIR is not set (point it at the shared scenes)".to_string())?;
    let file = match name {
        "cornell-box" => "CornellBox-Original.obj".to_string(),
        n => format!("{n}.obj"),
    };
    let p = PathBuf::from(dir).join(name).join(file);
    if p.is_file() {
        Ok(p)
    } else {
        Err(format!("{}: no such scene file", p.display()))
    }
}

/// Every triangle of an OBJ file (polygons fan-triangulated), in file order.
pub fn load_obj(path: &std::path::Path) -> Result<Vec<Triangle>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut verts: Vec<Vec3> = Vec::new();
    let mut tris = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let mut it = line.split_whitespace();
        let at = |what: &str| format!("{}:{}: {what}", path.display(), ln + 1);
        match it.next() {
            Some("v") => {
                let mut c = [0.0f32; 3];
                for x in &mut c {
                    *x = it
                        .next()
                        .and_then(|s| s.parse().ok())
                        .ok_or_else(|| at("bad vertex"))?;
                }
                verts.push(Vec3::from(c));
            }
            Some("f") => {
                let mut idx = Vec::new();
                for tok in it {
                    let first = tok.split('/').next().unwrap_or("");
                    let i: i64 = first.parse().map_err(|_| at("bad face index"))?;
                    let i = if i < 0 { verts.len() as i64 + i } else { i - 1 };
                    if i < 0 || i as usize >= verts.len() {
                        return Err(at("face index out of range"));
                    }
                    idx.push(i as usize);
                }
                for k in 1..idx.len().saturating_sub(1) {
                    tris.push(Triangle::new(
                        verts[idx[0]],
                        verts[idx[k]],
                        verts[idx[k + 1]],
                    ));
                }
            }
            _ => {}
        }
    }
    Ok(tris)
}
