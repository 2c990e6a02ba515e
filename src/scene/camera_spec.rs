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
            if !(f > 0.0) {
                bail!("camera.focus_distance must be positive, got {f}");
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

#[cfg(test)]
mod tests {
    use super::*;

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
