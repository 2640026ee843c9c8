//! Scene manifests `scenes/NAME.toml`: which mesh (an OBJ, glTF or PLY file relative to the scene
//! directory, [`super::MeshFormat`]), its up axis and scale, one point light and a camera flight.
//! The bundled manifests are embedded in the binary, so they are found wherever the executable
//! runs. Keys are read one by one so that every error names
//! the manifest and the key at fault.
//!
//! ```toml
//! mesh = "sponza/sponza.obj"   # .obj, .gltf, .glb or .ply, relative to --scene-dir / $SIROH_SCENE_DIR
//! up = "y"                     # "x", "y" or "z": the mesh's up axis (the camera's up)
//! scale = 1.0                  # applied to every vertex; everything below is in scaled units
//! [light]
//! position = [0.0, 12.0, 0.0]
//! intensity = 1.0              # radiant intensity, arbitrary units
//! [camera]
//! vfov_deg = 60.0
//! [[flight]]                   # two or more keyframes; the loop closes by itself
//! position = [-10.0, 2.0, 0.0]
//! look_at = [0.0, 3.0, 0.0]
//! ```

use std::path::{Path, PathBuf};

use glam::Vec3;
use toml::{Table, Value};

use super::{Flight, Keyframe, PointLight, SceneError};

/// The manifests shipped in `scenes/`, by name, embedded at compile time.
pub const BUNDLED: &[(&str, &str)] = &[
    ("sponza", include_str!("../../scenes/sponza.toml")),
    ("sibenik", include_str!("../../scenes/sibenik.toml")),
    ("conference", include_str!("../../scenes/conference.toml")),
    ("cornell-box", include_str!("../../scenes/cornell-box.toml")),
];

/// A parsed manifest.
#[derive(Clone, Debug, PartialEq)]
pub struct Manifest {
    /// Scene name (the manifest's file stem).
    pub name: String,
    /// Where the manifest came from (for messages): `scenes/NAME.toml` or a real path.
    pub origin: PathBuf,
    /// Mesh path relative to the scene directory.
    pub mesh: PathBuf,
    /// World up (unit axis).
    pub up: Vec3,
    /// Uniform scale applied to the mesh's vertices.
    pub scale: f32,
    /// The point light (scaled units); without `[light]`, the bare mesh's default
    /// ([`super::default_light`] of the scaled mesh, about `up`).
    pub light: Option<PointLight>,
    /// The camera flight (scaled units); without `[[flight]]`, the bare mesh's default
    /// ([`super::default_flight`]) with the manifest's field of view.
    pub flight: Option<Flight>,
    /// `camera.vfov_deg` (default 60).
    pub vfov_deg: f32,
}

impl Manifest {
    /// The bundled manifest called `name`, if any.
    pub fn bundled(name: &str) -> Option<Result<Manifest, SceneError>> {
        BUNDLED
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(n, text)| Manifest::parse(n, Path::new(&format!("scenes/{n}.toml")), text))
    }

    /// Read a manifest file from disk; its name is the file stem.
    pub fn from_file(path: &Path) -> Result<Manifest, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|source| SceneError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "manifest".into());
        Manifest::parse(&name, path, &text)
    }

    /// Parse manifest text; `origin` is used in error messages.
    pub fn parse(name: &str, origin: &Path, text: &str) -> Result<Manifest, SceneError> {
        let table: Table =
            text.parse()
                .map_err(|e: toml::de::Error| SceneError::ManifestSyntax {
                    path: origin.to_path_buf(),
                    message: e.message().to_string(),
                    line: e
                        .span()
                        .map(|s| text[..s.start.min(text.len())].lines().count().max(1)),
                })?;
        let r = Reader { origin };
        // Every key is one the manifest has: a misspelt one (`scal = 100`) would be ignored.
        r.known(
            &table,
            "",
            &["mesh", "up", "scale", "light", "camera", "flight"],
        )?;
        let mesh = PathBuf::from(r.string(&table, "mesh")?);
        let up_name = match table.get("up") {
            None => "y".to_string(),
            Some(_) => r.string(&table, "up")?,
        };
        let up = match up_name.as_str() {
            "x" => Vec3::X,
            "y" => Vec3::Y,
            "z" => Vec3::Z,
            other => {
                return Err(r.bad(
                    "up",
                    format!(
                        "`{}` is not one of x, y, z",
                        crate::text::escape_control(other)
                    ),
                ))
            }
        };
        let scale = match table.get("scale") {
            None => 1.0,
            Some(v) => r.number(v, "scale")?,
        };
        if !(scale.is_finite() && scale > 0.0) {
            return Err(r.bad("scale", format!("{scale} is not a positive finite number")));
        }
        let light = match table.get("light") {
            None => None,
            Some(_) => {
                let light_table = r.table(&table, "light")?;
                r.known(light_table, "light.", &["position", "intensity"])?;
                Some(PointLight {
                    position: r.vec3(light_table, "light.position")?,
                    intensity: match light_table.get("intensity") {
                        None => 1.0,
                        Some(v) => r.number(v, "light.intensity")?,
                    },
                })
            }
        };
        let vfov_deg = match table.get("camera") {
            None => 60.0,
            Some(_) => {
                let camera = r.table(&table, "camera")?;
                r.known(camera, "camera.", &["vfov_deg"])?;
                match camera.get("vfov_deg") {
                    None => 60.0,
                    Some(v) => r.number(v, "camera.vfov_deg")?,
                }
            }
        };
        if !(vfov_deg > 0.0 && vfov_deg < 180.0) {
            return Err(r.bad("camera.vfov_deg", format!("{vfov_deg} is not in (0, 180)")));
        }
        let keys = match table.get("flight") {
            None => None,
            Some(Value::Array(keys)) => Some(keys),
            Some(_) => return Err(r.bad("flight", "is not a list of [[flight]] keyframes".into())),
        };
        let flight = match keys {
            None => None,
            Some(keys) => Some(Flight::new(r.keyframes(keys)?, up, vfov_deg)),
        };
        Ok(Manifest {
            name: name.to_string(),
            origin: origin.to_path_buf(),
            mesh,
            up,
            scale,
            light,
            flight,
            vfov_deg,
        })
    }
}

impl Reader<'_> {
    /// The `[[flight]]` keyframes: two or more, each with a position and a look-at point apart.
    fn keyframes(&self, keys: &[Value]) -> Result<Vec<Keyframe>, SceneError> {
        let r = self;
        if keys.len() < 2 {
            return Err(r.bad(
                "flight",
                format!("{} keyframe(s); needs two or more", keys.len()),
            ));
        }
        let mut frames = Vec::with_capacity(keys.len());
        for (i, key) in keys.iter().enumerate() {
            let Value::Table(key) = key else {
                return Err(r.bad(&format!("flight[{i}]"), "is not a table".into()));
            };
            r.known(key, &format!("flight[{i}]."), &["position", "look_at"])?;
            let position = r.vec3(key, &format!("flight[{i}].position"))?;
            let look_at = r.vec3(key, &format!("flight[{i}].look_at"))?;
            if look_at == position {
                return Err(r.bad(
                    &format!("flight[{i}].look_at"),
                    format!(
                        "{look_at} is the keyframe's position: the camera has no view direction"
                    ),
                ));
            }
            frames.push(Keyframe { position, look_at });
        }
        Ok(frames)
    }
}

/// Typed key access with errors that name the manifest and the (dotted) key.
struct Reader<'a> {
    origin: &'a Path,
}

impl Reader<'_> {
    fn bad(&self, key: &str, message: String) -> SceneError {
        SceneError::Manifest {
            path: self.origin.to_path_buf(),
            key: key.to_string(),
            message,
        }
    }

    /// An error naming the first key of `table` not in `keys` (`prefix` dots it).
    fn known(&self, table: &Table, prefix: &str, keys: &[&str]) -> Result<(), SceneError> {
        match table.keys().find(|k| !keys.contains(&k.as_str())) {
            Some(k) => Err(self.bad(
                &format!("{prefix}{k}"),
                format!("unknown key (expected one of {})", keys.join(", ")),
            )),
            None => Ok(()),
        }
    }

    fn get<'t>(&self, table: &'t Table, dotted: &str) -> Result<&'t Value, SceneError> {
        let leaf = dotted.rsplit('.').next().unwrap_or(dotted);
        table
            .get(leaf)
            .ok_or_else(|| self.bad(dotted, "missing".into()))
    }

    fn string(&self, table: &Table, key: &str) -> Result<String, SceneError> {
        match self.get(table, key)? {
            Value::String(s) => Ok(s.clone()),
            other => Err(self.bad(
                key,
                format!("expected a string, found {}", other.type_str()),
            )),
        }
    }

    fn table<'t>(&self, table: &'t Table, key: &str) -> Result<&'t Table, SceneError> {
        match self.get(table, key)? {
            Value::Table(t) => Ok(t),
            other => Err(self.bad(key, format!("expected a table, found {}", other.type_str()))),
        }
    }

    fn number(&self, value: &Value, key: &str) -> Result<f32, SceneError> {
        let x = match value {
            Value::Float(x) => *x,
            Value::Integer(i) => *i as f64,
            other => {
                return Err(self.bad(
                    key,
                    format!("expected a number, found {}", other.type_str()),
                ))
            }
        };
        if !x.is_finite() {
            Err(self.bad(key, format!("{x} is not finite")))
        } else if x.abs() > f32::MAX as f64 {
            // Written finite, but f32 would make it infinite: name the number written.
            Err(self.bad(
                key,
                format!(
                    "{} is beyond f32's range (±3.4e38)",
                    crate::text::compact(x)
                ),
            ))
        } else {
            Ok(x as f32)
        }
    }

    fn vec3(&self, table: &Table, key: &str) -> Result<Vec3, SceneError> {
        match self.get(table, key)? {
            Value::Array(a) if a.len() == 3 => Ok(Vec3::new(
                self.number(&a[0], key)?,
                self.number(&a[1], key)?,
                self.number(&a[2], key)?,
            )),
            other => Err(self.bad(key, format!("expected [x, y, z], found {other}"))),
        }
    }
}
