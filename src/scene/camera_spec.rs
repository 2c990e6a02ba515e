//! A camera written out: the native scene format's `camera`, the job
//! record's camera, the value of `--camera` and `settings.camera` as JSON,
//! and the body of a camera change (`PATCH /api/v1/jobs/{id}`). One form,
//! so that the camera a viewer moved to renders again from the CLI.

use super::Camera;
use anyhow::{Result, bail};
use glam::DVec3;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    pub position: [f64; 3],
    pub look_at: [f64; 3],
    #[serde(default = "default_up")]
    pub up: [f64; 3],
    /// Full vertical field of view in degrees.
    pub vfov: f64,
    #[serde(default)]
    pub aperture_radius: f64,
    /// Defaults to the distance to `look_at`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub focus_distance: Option<f64>,
}

fn default_up() -> [f64; 3] {
    [0.0, 1.0, 0.0]
}

impl CameraSpec {
    /// The camera, checked as scene validation checks cameras (the error
    /// names the key).
    pub fn to_camera(&self) -> Result<Camera> {
        if !(self.vfov > 0.0 && self.vfov < 180.0) {
            bail!("camera.vfov must be in (0, 180) degrees, got {}", self.vfov);
        }
        let mut camera = Camera::look_at(
            self.position.into(),
            self.look_at.into(),
            self.up.into(),
            self.vfov,
        );
        if !camera.forward.is_finite() {
            bail!("camera.look_at must differ from camera.position");
        }
        camera.aperture_radius = self.aperture_radius;
        if let Some(f) = self.focus_distance {
            if !(f > 0.0 && f <= super::validate::MAX_FOCUS_DISTANCE) {
                bail!(
                    "camera.focus_distance must be positive and at most {:e}, got {f}",
                    super::validate::MAX_FOCUS_DISTANCE
                );
            }
            camera.focus_distance = f;
        }
        super::validate::check_camera(&camera, "camera")?;
        Ok(camera)
    }

    /// `camera` written out, its target at the focus distance.
    pub fn of(camera: &Camera) -> Self {
        let target: DVec3 = camera.position + camera.forward.normalize() * camera.focus_distance;
        CameraSpec {
            position: camera.position.to_array(),
            look_at: target.to_array(),
            up: camera.up.to_array(),
            vfov: camera.vfov_degrees,
            aperture_radius: camera.aperture_radius,
            focus_distance: Some(camera.focus_distance),
        }
    }

    /// A camera given as JSON text (`--camera '{...}'`); the error names
    /// the key.
    pub fn parse(json: &str) -> Result<Self> {
        Self::from_value(
            serde_json::from_str(json)
                .map_err(|e| anyhow::anyhow!("the camera is not JSON: {e}"))?,
        )
    }

    /// A camera given as a JSON value (a camera change's body).
    pub fn from_value(value: serde_json::Value) -> Result<Self> {
        serde_path_to_error::deserialize(value).map_err(|e| match e.path().to_string().as_str() {
            "." => anyhow::anyhow!("camera: {}", e.inner()),
            path => anyhow::anyhow!("camera.{path}: {}", e.inner()),
        })
    }
}

/// Which camera a render looks through: one of the file's (glTF), by index
/// in its order or by name, or a camera written out (`settings.camera`,
/// `--camera`).
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum CameraChoice {
    Index(usize),
    Name(String),
    Spec(CameraSpec),
}

impl CameraChoice {
    /// `--camera`'s text: JSON for a camera written out, digits for an
    /// index, anything else a name.
    pub fn parse(text: &str) -> Result<Self> {
        if text.trim_start().starts_with('{') {
            return Ok(CameraChoice::Spec(CameraSpec::parse(text)?));
        }
        Ok(match text.parse::<usize>() {
            Ok(i) => CameraChoice::Index(i),
            Err(_) => CameraChoice::Name(text.to_owned()),
        })
    }
}

impl std::fmt::Display for CameraChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CameraChoice::Index(i) => write!(f, "{i}"),
            CameraChoice::Name(name) => write!(f, "{name}"),
            CameraChoice::Spec(spec) => write!(f, "{}", serde_json::json!(spec)),
        }
    }
}

/// An index, a name, or a camera object; the text forms of records written
/// before cameras were typed (`"1"`, `"{...}"`) read as what they meant.
impl<'de> Deserialize<'de> for CameraChoice {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        use serde::de::Error;
        match serde_json::Value::deserialize(d)? {
            serde_json::Value::Number(n) => n
                .as_u64()
                .and_then(|i| usize::try_from(i).ok())
                .map(CameraChoice::Index)
                .ok_or_else(|| {
                    D::Error::custom(format!(
                        "a camera index is a whole number from 0, found {n}"
                    ))
                }),
            serde_json::Value::String(text) => {
                CameraChoice::parse(&text).map_err(|e| D::Error::custom(format!("{e:#}")))
            }
            spec @ serde_json::Value::Object(_) => CameraSpec::from_value(spec)
                .map(CameraChoice::Spec)
                .map_err(|e| D::Error::custom(format!("{e:#}"))),
            other => Err(D::Error::custom(format!(
                "expected a camera object, or the index or name of one of the scene's cameras, found {other}"
            ))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_camera_choice_reads_its_forms_and_writes_the_typed_one() {
        let read = |json: &str| serde_json::from_str::<CameraChoice>(json);
        assert_eq!(read("1").unwrap(), CameraChoice::Index(1));
        assert_eq!(read("\"1\"").unwrap(), CameraChoice::Index(1));
        assert_eq!(
            read("\"Front\"").unwrap(),
            CameraChoice::Name("Front".into())
        );
        let object = r#"{"position":[0,0,1],"look_at":[0,0,0],"vfov":40}"#;
        let spec = read(object).unwrap();
        assert!(matches!(spec, CameraChoice::Spec(_)));
        assert_eq!(read(&serde_json::to_string(object).unwrap()).unwrap(), spec);
        let written = serde_json::to_value(&spec).unwrap();
        assert!(written.is_object(), "{written}");
        assert_eq!(
            serde_json::from_value::<CameraChoice>(written).unwrap(),
            spec
        );
        assert!(read("-1").is_err() && read("true").is_err());
        let e = read(r#"{"position":[0,0,1],"look_at":[0,0,0],"fov":40}"#).unwrap_err();
        assert!(e.to_string().contains("fov"), "{e}");
    }

    #[test]
    fn a_camera_written_out_reads_back_as_itself() {
        let mut camera = Camera::look_at(
            DVec3::new(1.0, 2.0, 3.0),
            DVec3::new(0.0, 1.0, -1.0),
            DVec3::Y,
            35.0,
        );
        camera.aperture_radius = 0.05;
        camera.focus_distance = 2.5;
        let again = CameraSpec::of(&camera).to_camera().unwrap();
        assert!((again.position - camera.position).length() < 1e-12);
        assert!((again.forward - camera.forward.normalize()).length() < 1e-12);
        assert_eq!((again.vfov_degrees, again.aperture_radius), (35.0, 0.05));
        assert!((again.focus_distance - 2.5).abs() < 1e-12);
    }

    #[test]
    fn bad_cameras_say_what_is_wrong() {
        let spec = |json: &str| CameraSpec::parse(json).and_then(|s| s.to_camera());
        for (json, says) in [
            (
                r#"{"position":[0,0,0],"look_at":[0,0,0],"vfov":40}"#,
                "differ",
            ),
            (
                r#"{"position":[0,0,0],"look_at":[0,0,-1],"vfov":0}"#,
                "vfov",
            ),
            (
                r#"{"position":[0,0,0],"look_at":[0,1,0],"vfov":40}"#,
                "parallel",
            ),
            (
                r#"{"position":[0,0,0],"look_at":[0,0,-1],"vfov":40,"focus_distance":-1}"#,
                "focus_distance",
            ),
            (
                r#"{"position":[0,0,0],"look_at":[0,0,-1],"fov":40}"#,
                "unknown field `fov`",
            ),
            (
                r#"{"position":[0,0],"look_at":[0,0,-1],"vfov":40}"#,
                "position",
            ),
        ] {
            let e = format!("{:#}", spec(json).unwrap_err());
            assert!(e.contains(says), "{json}: {e}");
        }
    }
}
