//! A published image of a job: the estimate, which tiles changed when, the
//! film's other planes when a viewer asked for them, and each tile's PNG
//! encoded once per look (view.rs) and shared by the viewers that have it.

use super::view::{Look, relative_error};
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
        let max_depth = depth
            .iter()
            .copied()
            .filter(|d| d.is_finite())
            .fold(0.0, f32::max);
        let variance = snapshot.variance_of_mean().pixels;
        let estimated_rel_mse = mean
            .pixels
            .iter()
            .zip(&variance)
            .map(|(m, v)| relative_error(*m, *v) as f64)
            .sum::<f64>()
            / mean.pixels.len().max(1) as f64;
        FramePlanes {
            variance,
            estimated_rel_mse,
            albedo: snapshot.albedo().pixels,
            normal: snapshot.normal().pixels,
            depth,
            samples: snapshot.sum.iter().map(|s| s[3] as u32).collect(),
            max_depth,
        }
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
