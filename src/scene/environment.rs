//! Environment maps: equirectangular HDR images (Radiance `.hdr` or `.exr`)
//! seen by every ray that leaves the scene.
//!
//! Convention: texel (u, v) with u, v in [0, 1) from the top-left is the
//! direction with polar angle theta = pi v from +y and azimuth
//! phi = 2 pi (u - 0.5) measured from -z towards +x, so the image's centre is
//! seen looking down -z. `rotation_degrees` turns the map about +y.

use anyhow::{Context, Result, bail};
use glam::Vec3;
use std::sync::Arc;

#[derive(Clone, Debug, PartialEq)]
pub struct EnvironmentMap {
    pub width: u32,
    pub height: u32,
    /// Linear RGB radiance, row-major from the top-left.
    pub texels: Arc<Vec<[f32; 3]>>,
    pub intensity: f32,
    pub rotation_degrees: f32,
}

impl EnvironmentMap {
    /// Decodes an `.hdr` or `.exr` image; `name` is for messages.
    pub fn decode(bytes: &[u8], name: &str) -> Result<Self> {
        let format = image::guess_format(bytes)
            .with_context(|| format!("{name}: not a Radiance HDR or OpenEXR image"))?;
        if !matches!(
            format,
            image::ImageFormat::Hdr | image::ImageFormat::OpenExr
        ) {
            bail!("{name}: environment maps must be Radiance .hdr or .exr, not {format:?}");
        }
        let img = image::load_from_memory_with_format(bytes, format)
            .with_context(|| format!("{name}: cannot decode"))?;
        let rgb = img.to_rgb32f();
        let (width, height) = rgb.dimensions();
        if width < 2 || height < 1 {
            bail!("{name}: a {width}x{height} image is too small for an environment map");
        }
        // Out-of-range pixels are refused by scene::validate, naming them.
        let texels: Vec<[f32; 3]> = rgb.pixels().map(|p| p.0).collect();
        Ok(EnvironmentMap {
            width,
            height,
            texels: Arc::new(texels),
            intensity: 1.0,
            rotation_degrees: 0.0,
        })
    }

    /// Radiance arriving from direction `d` (nearest texel, as sampled).
    pub fn radiance(&self, d: Vec3) -> Vec3 {
        let (u, v) = self.direction_to_uv(d);
        let x = ((u * self.width as f32) as u32).min(self.width - 1);
        let y = ((v * self.height as f32) as u32).min(self.height - 1);
        Vec3::from(self.texels[(y * self.width + x) as usize]) * self.intensity
    }

    pub fn direction_to_uv(&self, d: Vec3) -> (f32, f32) {
        let d = d.normalize();
        let phi = d.x.atan2(-d.z) - self.rotation_degrees.to_radians();
        let u = (phi / std::f32::consts::TAU + 0.5).rem_euclid(1.0);
        let v = d.y.clamp(-1.0, 1.0).acos() / std::f32::consts::PI;
        (u, v)
    }

    pub fn uv_to_direction(&self, u: f32, v: f32) -> Vec3 {
        let phi = std::f32::consts::TAU * (u - 0.5) + self.rotation_degrees.to_radians();
        let theta = std::f32::consts::PI * v;
        Vec3::new(
            theta.sin() * phi.sin(),
            theta.cos(),
            -theta.sin() * phi.cos(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uv_and_directions_invert_each_other() {
        let map = EnvironmentMap {
            width: 4,
            height: 2,
            texels: Arc::new(vec![[0.0; 3]; 8]),
            intensity: 1.0,
            rotation_degrees: 30.0,
        };
        for (u, v) in [(0.1, 0.2), (0.5, 0.5), (0.9, 0.8)] {
            let (u2, v2) = map.direction_to_uv(map.uv_to_direction(u, v));
            assert!(
                (u - u2).abs() < 1e-5 && (v - v2).abs() < 1e-5,
                "{u},{v} -> {u2},{v2}"
            );
        }
        let centre = EnvironmentMap {
            rotation_degrees: 0.0,
            ..map
        };
        assert!((centre.uv_to_direction(0.5, 0.5) - Vec3::NEG_Z).length() < 1e-6);
        assert!((centre.uv_to_direction(0.75, 0.5) - Vec3::X).length() < 1e-6);
    }

    #[test]
    fn the_shared_studio_hdr_decodes_despite_its_extra_header_lines() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/studio_small_03_1k.hdr");
        let map =
            EnvironmentMap::decode(&std::fs::read(&path).expect("shared HDRI"), "studio").unwrap();
        assert_eq!((map.width, map.height), (1024, 512));
        let mean: f64 = map
            .texels
            .iter()
            .map(|t| (0.2126 * t[0] + 0.7152 * t[1] + 0.0722 * t[2]) as f64)
            .sum::<f64>()
            / map.texels.len() as f64;
        assert!((mean - 1.85).abs() < 0.05, "mean luminance {mean}");
    }
}
