//! Images leaving the renderer: linear HDR EXR, and PNG after exposure, a
//! tonemapper and the sRGB transfer curve.
//!
//! View transforms are in `tonemap`.

mod tonemap;

use anyhow::{Context, Result, bail};
use std::path::Path;

/// Linear RGB radiance, row-major from the top-left pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<[f32; 3]>,
}

pub use tonemap::Tonemap;

impl Image {
    pub fn new(width: u32, height: u32, pixels: Vec<[f32; 3]>) -> Self {
        assert_eq!(pixels.len(), width as usize * height as usize);
        Image {
            width,
            height,
            pixels,
        }
    }

    /// Mean of each channel over the image.
    /// Averages `factor` x `factor` blocks: what a render at 1/factor the
    /// resolution with a box pixel filter estimates.
    pub fn box_downsample(&self, factor: u32) -> Image {
        let (w, h) = (self.width / factor, self.height / factor);
        let mut pixels = vec![[0.0f32; 3]; (w * h) as usize];
        let scale = 1.0 / (factor * factor) as f32;
        for y in 0..h * factor {
            for x in 0..w * factor {
                let src = self.pixels[(y * self.width + x) as usize];
                let dst = &mut pixels[((y / factor) * w + x / factor) as usize];
                for c in 0..3 {
                    dst[c] += src[c] * scale;
                }
            }
        }
        Image::new(w, h, pixels)
    }

    pub fn mean_rgb(&self) -> [f64; 3] {
        let mut acc = [0.0f64; 3];
        for p in &self.pixels {
            for c in 0..3 {
                acc[c] += p[c] as f64;
            }
        }
        acc.map(|a| a / self.pixels.len().max(1) as f64)
    }

    pub fn to_srgb8(&self, exposure: f32, tonemap: Tonemap) -> image::RgbImage {
        let scale = exposure.exp2();
        let mut out = image::RgbImage::new(self.width, self.height);
        for (dst, src) in out.pixels_mut().zip(&self.pixels) {
            let mapped = tonemap.apply(src.map(|v| v * scale));
            *dst = image::Rgb(mapped.map(|v| (linear_to_srgb(v) * 255.0 + 0.5) as u8));
        }
        out
    }

    pub fn write_png(&self, path: &Path, exposure: f32, tonemap: Tonemap) -> Result<()> {
        self.to_srgb8(exposure, tonemap)
            .save_with_format(path, image::ImageFormat::Png)
            .with_context(|| format!("writing {}", path.display()))
    }

    /// The linear image as OpenEXR bytes (RGB, f32).
    pub fn encode_exr(&self) -> Result<Vec<u8>> {
        let data: Vec<f32> = self.pixels.iter().flatten().copied().collect();
        let img = image::Rgb32FImage::from_raw(self.width, self.height, data)
            .expect("pixel count matches size");
        let mut out = std::io::Cursor::new(Vec::new());
        img.write_to(&mut out, image::ImageFormat::OpenExr)
            .context("encoding EXR")?;
        Ok(out.into_inner())
    }

    pub fn write_exr(&self, path: &Path) -> Result<()> {
        std::fs::write(path, self.encode_exr()?)
            .with_context(|| format!("writing {}", path.display()))
    }

    /// Writes the image with auxiliary layers as one EXR: channels R, G, B,
    /// then `albedo.R/G/B`, `normal.X/Y/Z` (world space) and `depth.Z`, the
    /// usual single-part layer naming.
    pub fn write_exr_with_aovs(
        &self,
        path: &Path,
        albedo: &Image,
        normal: &Image,
        depth: &Image,
    ) -> Result<()> {
        use exr::prelude::{
            AnyChannel, AnyChannels, Encoding, FlatSamples, Layer, LayerAttributes, SmallVec,
            WritableImage,
        };
        let plane =
            |img: &Image, c: usize| -> Vec<f32> { img.pixels.iter().map(|p| p[c]).collect() };
        let ch = |name: &str, data: Vec<f32>| AnyChannel::new(name, FlatSamples::F32(data));
        let list = vec![
            ch("R", plane(self, 0)),
            ch("G", plane(self, 1)),
            ch("B", plane(self, 2)),
            ch("albedo.R", plane(albedo, 0)),
            ch("albedo.G", plane(albedo, 1)),
            ch("albedo.B", plane(albedo, 2)),
            ch("normal.X", plane(normal, 0)),
            ch("normal.Y", plane(normal, 1)),
            ch("normal.Z", plane(normal, 2)),
            ch("depth.Z", plane(depth, 0)),
        ];
        let size = (self.width as usize, self.height as usize);
        let layer = Layer::new(
            size,
            LayerAttributes::default(),
            Encoding::FAST_LOSSLESS,
            AnyChannels::sort(SmallVec::from_vec(list)),
        );
        exr::prelude::Image::from_layer(layer)
            .write()
            .to_file(path)
            .with_context(|| format!("writing {}", path.display()))
    }

    /// Reads an RGB(A) EXR as linear radiance (alpha dropped).
    pub fn read_exr(path: &Path) -> Result<Image> {
        let img = image::ImageReader::open(path)
            .with_context(|| format!("opening {}", path.display()))?
            .with_guessed_format()?
            .decode()
            .with_context(|| format!("decoding {}", path.display()))?;
        if img.color().channel_count() < 3 {
            bail!("{}: expected an RGB image", path.display());
        }
        let rgb = img.to_rgb32f();
        let pixels = rgb.pixels().map(|p| p.0).collect();
        Ok(Image::new(rgb.width(), rgb.height(), pixels))
    }
}

pub fn linear_to_srgb(x: f32) -> f32 {
    if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_curve_is_continuous_and_maps_endpoints() {
        assert_eq!(linear_to_srgb(0.0), 0.0);
        assert!((linear_to_srgb(1.0) - 1.0).abs() < 1e-6);
        let a = 12.92 * 0.003_130_8;
        let b = 1.055 * 0.003_130_8f32.powf(1.0 / 2.4) - 0.055;
        assert!((a - b).abs() < 1e-4);
    }

    #[test]
    fn exr_round_trips_linear_values() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.exr");
        let img = Image::new(2, 1, vec![[0.25, 1.5, 100.0], [0.0, 1e-3, 7.0]]);
        img.write_exr(&path).unwrap();
        assert_eq!(Image::read_exr(&path).unwrap(), img);
    }
}
