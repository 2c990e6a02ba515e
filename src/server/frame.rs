//! A published image of a job: the estimate, which tiles changed when, the
//! film's other planes when a viewer asked for them, and each tile's PNG
//! encoded once per look (view.rs) and shared by the viewers that have it.

use super::view::{Look, image_relative_error};
use crate::film::FilmSnapshot;
use crate::output::Image;
use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

/// Distinct looks a frame keeps encoded tiles for; tiles of further looks
/// are encoded for each viewer (a viewer cycling exposures cannot grow a
/// frame without bound).
const CACHED_LOOKS: usize = 8;

/// What the film holds per pixel besides the estimate.
#[derive(Debug)]
pub struct FramePlanes {
    /// Variance of the mean, per channel.
    pub variance: Vec<[f32; 3]>,
    pub albedo: Vec<[f32; 3]>,
    pub normal: Vec<[f32; 3]>,
    pub depth: Vec<f32>,
    /// Samples of each pixel (adaptive sampling stops some early).
    pub samples: Vec<u32>,
    /// Largest finite depth: the depth channel's white.
    pub max_depth: f32,
    /// The image's relMSE estimated from each pixel's variance of the mean
    /// (view::relative_error, averaged over the pixels).
    pub estimated_rel_mse: f64,
}

impl FramePlanes {
    /// The planes of `snapshot`, whose estimate is `mean`.
    pub fn of(snapshot: &FilmSnapshot, mean: &Image) -> Self {
        let depth: Vec<f32> = snapshot.depth().pixels.iter().map(|p| p[0]).collect();
        let samples = snapshot.sum.iter().map(|s| s[3] as u32).collect();
        FramePlanes::new(
            snapshot.variance_of_mean().pixels,
            snapshot.albedo().pixels,
            snapshot.normal().pixels,
            depth,
            samples,
            mean,
        )
    }

    fn new(
        variance: Vec<[f32; 3]>,
        albedo: Vec<[f32; 3]>,
        normal: Vec<[f32; 3]>,
        depth: Vec<f32>,
        samples: Vec<u32>,
        mean: &Image,
    ) -> Self {
        let max_depth = depth
            .iter()
            .copied()
            .filter(|d| d.is_finite())
            .fold(0.0, f32::max);
        let estimated_rel_mse = image_relative_error(&mean.pixels, &variance);
        FramePlanes {
            variance,
            albedo,
            normal,
            depth,
            samples,
            max_depth,
            estimated_rel_mse,
        }
    }

    /// The planes as one OpenEXR file of `width` x `height`: channels
    /// `variance.R/G/B`, `albedo.R/G/B`, `normal.X/Y/Z`, `depth.Z` and
    /// `samples.N` (a finished job keeps them beside its image).
    pub fn encode_exr(&self, width: u32, height: u32) -> anyhow::Result<Vec<u8>> {
        use exr::prelude::{
            AnyChannel, AnyChannels, Encoding, FlatSamples, Layer, LayerAttributes, SmallVec,
            WritableImage,
        };
        let mut list = Vec::new();
        for (name, plane) in [
            ("variance", &self.variance),
            ("albedo", &self.albedo),
            ("normal", &self.normal),
        ] {
            let axes = if name == "normal" {
                ["X", "Y", "Z"]
            } else {
                ["R", "G", "B"]
            };
            for (c, axis) in axes.iter().enumerate() {
                let data = plane.iter().map(|p| p[c]).collect();
                list.push(AnyChannel::new(
                    format!("{name}.{axis}").as_str(),
                    FlatSamples::F32(data),
                ));
            }
        }
        list.push(AnyChannel::new(
            "depth.Z",
            FlatSamples::F32(self.depth.clone()),
        ));
        let samples = self.samples.iter().map(|&n| n as f32).collect();
        list.push(AnyChannel::new("samples.N", FlatSamples::F32(samples)));
        let layer = Layer::new(
            (width as usize, height as usize),
            LayerAttributes::default(),
            Encoding::FAST_LOSSLESS,
            AnyChannels::sort(SmallVec::from_vec(list)),
        );
        let mut out = std::io::Cursor::new(Vec::new());
        exr::prelude::Image::from_layer(layer)
            .write()
            .to_buffered(&mut out)
            .map_err(|e| anyhow::anyhow!("encoding the planes: {e}"))?;
        Ok(out.into_inner())
    }

    /// The planes `encode_exr` wrote, for the image `mean`.
    pub fn read_exr(path: &std::path::Path, mean: &Image) -> anyhow::Result<Self> {
        let image = exr::prelude::read_first_flat_layer_from_file(path)
            .map_err(|e| anyhow::anyhow!("reading {}: {e}", path.display()))?;
        let layer = &image.layer_data;
        let size = (mean.width as usize, mean.height as usize);
        anyhow::ensure!(
            layer.size.width() == size.0 && layer.size.height() == size.1,
            "{}: {}x{} planes for a {}x{} image",
            path.display(),
            layer.size.width(),
            layer.size.height(),
            size.0,
            size.1
        );
        let channel = |name: &str| -> anyhow::Result<Vec<f32>> {
            layer
                .channel_data
                .list
                .iter()
                .find(|c| c.name.to_string() == name)
                .map(|c| c.sample_data.values_as_f32().collect())
                .ok_or_else(|| anyhow::anyhow!("{}: no channel {name}", path.display()))
        };
        let rgb = |name: &str, axes: [&str; 3]| -> anyhow::Result<Vec<[f32; 3]>> {
            let [a, b, c] = axes.map(|x| channel(&format!("{name}.{x}")));
            let (a, b, c) = (a?, b?, c?);
            Ok((0..a.len()).map(|i| [a[i], b[i], c[i]]).collect())
        };
        Ok(FramePlanes::new(
            rgb("variance", ["R", "G", "B"])?,
            rgb("albedo", ["R", "G", "B"])?,
            rgb("normal", ["X", "Y", "Z"])?,
            channel("depth.Z")?,
            channel("samples.N")?.iter().map(|&n| n as u32).collect(),
            mean,
        ))
    }

    fn bytes(&self) -> usize {
        self.variance.len() * (3 * 12 + 8)
    }
}

type EncodedTiles = Arc<Vec<OnceLock<Vec<u8>>>>;

/// The accumulated image as last published, with which tiles changed when.
#[derive(Debug)]
pub struct Frame {
    pub image: Image,
    pub spp: u32,
    pub tile_size: u32,
    /// Per tile (row-major), the publication number of the frame that last changed it.
    pub tile_versions: Vec<u64>,
    pub planes: Option<FramePlanes>,
    /// The job's camera changes before this frame's accumulation began.
    pub camera_moves: u32,
    /// Per look, the PNG of each tile, encoded on first request.
    encoded: Mutex<HashMap<Look, EncodedTiles>>,
}

impl Frame {
    /// `tile_versions` holds, per tile, the publication number that last changed it.
    pub fn new(image: Image, spp: u32, tile_size: u32, tile_versions: Vec<u64>) -> Self {
        Frame {
            image,
            spp,
            tile_size,
            tile_versions,
            planes: None,
            camera_moves: 0,
            encoded: Mutex::new(HashMap::new()),
        }
    }

    pub fn of_camera(self, camera_moves: u32) -> Self {
        Frame {
            camera_moves,
            ..self
        }
    }

    pub fn with_planes(self, planes: FramePlanes) -> Self {
        assert_eq!(planes.variance.len(), self.image.pixels.len());
        Frame {
            planes: Some(planes),
            ..self
        }
    }

    /// A frame loaded from disk, whose tiles count as newer than any a
    /// viewer has: one watching as it was evicted from memory gets them all.
    pub fn whole(image: Image, spp: u32, tile_size: u32) -> Self {
        let tiles = (image.width.div_ceil(tile_size) * image.height.div_ceil(tile_size)) as usize;
        Frame::new(image, spp, tile_size, vec![u64::MAX; tiles])
    }

    /// Memory the frame's pixels hold.
    pub fn bytes(&self) -> usize {
        self.image.pixels.len() * std::mem::size_of::<[f32; 3]>()
            + self.planes.as_ref().map_or(0, FramePlanes::bytes)
    }

    pub fn tile_count(&self) -> usize {
        self.tile_versions.len()
    }

    /// The PNG of tile `index` in `look`; None when the look needs planes
    /// this frame was published without.
    pub fn tile_png_in(&self, index: usize, look: &Look) -> Option<Vec<u8>> {
        if look.needs_planes() && self.planes.is_none() {
            return None;
        }
        let encode = || encode_png_fast(&look.tile(self, self.tile_rect(index)));
        let tiles = {
            let mut encoded = self.encoded.lock().unwrap();
            match encoded.get(look) {
                Some(t) => Some(t.clone()),
                None if encoded.len() < CACHED_LOOKS => {
                    let t: EncodedTiles =
                        Arc::new((0..self.tile_count()).map(|_| OnceLock::new()).collect());
                    encoded.insert(*look, t.clone());
                    Some(t)
                }
                None => None,
            }
        };
        Some(match tiles {
            Some(t) => t[index].get_or_init(encode).clone(),
            None => encode(),
        })
    }

    pub fn tiles_x(&self) -> u32 {
        self.image.width.div_ceil(self.tile_size)
    }

    /// (x, y, w, h) of tile `index`.
    pub fn tile_rect(&self, index: usize) -> (u32, u32, u32, u32) {
        let tx = index as u32 % self.tiles_x();
        let ty = index as u32 / self.tiles_x();
        let (x, y) = (tx * self.tile_size, ty * self.tile_size);
        (
            x,
            y,
            self.tile_size.min(self.image.width - x),
            self.tile_size.min(self.image.height - y),
        )
    }
}

/// PNG with the fastest compression: for streaming, where latency matters more than bytes.
pub fn encode_png_fast(rgb: &image::RgbImage) -> Vec<u8> {
    use image::ImageEncoder;
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    let mut out = Vec::new();
    PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Sub)
        .write_image(
            rgb.as_raw(),
            rgb.width(),
            rgb.height(),
            image::ExtendedColorType::Rgb8,
        )
        .expect("encoding PNG into memory");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planes_read_back_as_they_were_written() {
        let (w, h) = (3u32, 2u32);
        let n = (w * h) as usize;
        let f = |i: usize, k: f32| [i as f32 * k, 0.5 + k, -(i as f32) - k];
        let mean = Image::new(w, h, (0..n).map(|i| f(i, 0.1)).collect());
        let planes = FramePlanes::new(
            (0..n).map(|i| f(i, 0.01).map(f32::abs)).collect(),
            (0..n).map(|i| f(i, 0.2)).collect(),
            (0..n).map(|i| f(i, 0.3)).collect(),
            (0..n).map(|i| 1.5 * i as f32).collect(),
            (0..n).map(|i| 4 + i as u32).collect(),
            &mean,
        );
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("planes.exr");
        std::fs::write(&path, planes.encode_exr(w, h).unwrap()).unwrap();
        let again = FramePlanes::read_exr(&path, &mean).unwrap();
        assert_eq!(again.variance, planes.variance);
        assert_eq!(again.albedo, planes.albedo);
        assert_eq!(again.normal, planes.normal);
        assert_eq!(again.depth, planes.depth);
        assert_eq!(again.samples, planes.samples);
        assert_eq!(again.max_depth, 7.5);
        assert_eq!(again.estimated_rel_mse, planes.estimated_rel_mse);
        let other = Image::new(2, 3, vec![[0.0; 3]; 6]);
        assert!(FramePlanes::read_exr(&path, &other).is_err());
    }
}
