//! Adaptive sampling: after `min_spp`, tiles of `tile`² pixels whose
//! estimated relMSE is at or below the noise threshold stop taking samples.
//! A check (shaders/film/adaptive.wgsl) estimates every tile's error from
//! the film's per-pixel sums and sums of squares and lists the pixels of the
//! tiles still above it; the integrators' passes then cover that list (the
//! ADAPTIVE shader def, frame.wgsl's `pass_pixel`) instead of image rows, so
//! the wavefront's path pool fills with active pixels only. The film counts
//! each pixel's samples, so the mean image needs nothing more.
//!
//! The estimate comes from the same samples it stops; docs/benchmarks.md,
//! "Adaptive sampling", measures what that costs in bias, and how the
//! estimate compares with the error against references.

use super::GpuContext;
use crate::film::Film;
use crate::gpu::bindings::{bind_buffers, storage_entry, uniform_entry};
use crate::gpu::readback::map_read;
use crate::gpu::shaders::{ADAPTIVE_TILES, ShaderDef, compute_pipeline};
use anyhow::Result;
use bytemuck::{Pod, Zeroable};

/// Tile side in pixels (`TILE` in the shader), unless set; 8 is the other
/// side offered (docs/benchmarks.md, "Adaptive sampling": smaller tiles
/// save more samples and stop more lucky ones early).
pub const DEFAULT_TILE: u32 = 16;
/// The tile sides offered: a check's workgroup is one tile.
pub const TILE_SIDES: [u32; 2] = [8, 16];
/// The range of `noise_threshold`, a relMSE: any positive normal f32 (a
/// threshold no tile reaches renders the uniform image), up to 1, above
/// which every tile would stop at `min_spp`.
pub const MIN_NOISE_THRESHOLD: f32 = f32::MIN_POSITIVE;
pub const MAX_NOISE_THRESHOLD: f32 = 1.0;
/// `listed` in the shader: pixels and tiles listed, the threshold, a pad.
const LISTED_BYTES: u64 = 16;
/// Samples every pixel takes before its tile may stop, unless set.
pub const DEFAULT_MIN_SPP: u32 = 16;

fn tile_defs(side: u32) -> [ShaderDef; 1] {
    [ShaderDef::UInt("ADAPTIVE_TILE", side)]
}

/// The noise threshold and when it starts to apply.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveSettings {
    /// What reaches it: every tile, or the image (`goal`).
    pub noise_threshold: f32,
    /// Samples every pixel takes first.
    pub min_spp: u32,
    pub goal: AdaptiveGoal,
    /// Tile side in pixels (TILE_SIDES).
    pub tile: u32,
}

/// What the noise threshold bounds.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    utoipa::ToSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum AdaptiveGoal {
    /// Every tile's estimated relMSE (Cycles' meaning: even noise). On the
    /// image's mean relMSE this spends what uniform sampling does
    /// (docs/benchmarks.md, "Adaptive sampling").
    #[default]
    Tiles,
    /// The image's estimated relMSE, reached with the fewest samples: each
    /// tile's share proportional to the square root of its variance.
    Image,
}

impl std::str::FromStr for AdaptiveGoal {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "tiles" => Ok(AdaptiveGoal::Tiles),
            "image" => Ok(AdaptiveGoal::Image),
            other => Err(format!("expected `tiles` or `image`, got `{other}`")),
        }
    }
}

impl AdaptiveSettings {
    pub fn validate(&self) -> Result<(), String> {
        if !(MIN_NOISE_THRESHOLD..=MAX_NOISE_THRESHOLD).contains(&self.noise_threshold) {
            return Err(format!(
                "noise_threshold must be {MIN_NOISE_THRESHOLD}..={MAX_NOISE_THRESHOLD} (a relMSE), got {}",
                self.noise_threshold
            ));
        }
        if self.min_spp < 2 {
            return Err(format!(
                "min_spp must be at least 2 (a variance needs two samples), got {}",
                self.min_spp
            ));
        }
        if !TILE_SIDES.contains(&self.tile) {
            return Err(format!(
                "adaptive_tile must be one of {TILE_SIDES:?} pixels, got {}",
                self.tile
            ));
        }
        Ok(())
    }
}

/// Where adaptive sampling stands, for progress and summaries.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdaptiveStats {
    pub tiles: u32,
    pub active_tiles: u32,
    pub active_pixels: u32,
    /// Pixel-samples rendered (what a uniform render of `spp` would spend
    /// is width x height x spp).
    pub samples_spent: u64,
    /// The image's estimated relMSE at the last check: the mean of the
    /// tiles' estimates weighted by their pixels.
    pub estimated_rel_mse: f64,
    pub checks: u32,
}

/// Which tiles still take samples, for viewers.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ActiveTiles {
    pub tile: u32,
    pub tiles_x: u32,
    pub tiles_y: u32,
    /// One bit per tile, row-major, least significant bit first.
    pub bits: Vec<u8>,
}

impl ActiveTiles {
    pub fn is_active(&self, tile: usize) -> bool {
        self.bits[tile / 8] >> (tile % 8) & 1 == 1
    }

    /// The bits as lowercase hex, two digits a byte (the stream's `active_tiles`).
    pub fn hex(&self) -> String {
        self.bits.iter().map(|b| format!("{b:02x}")).collect()
    }
}

/// What a checkpoint keeps of adaptive sampling: the tiles' estimates at
/// the last check (which chose the pixels still sampled) and when the next
/// check comes.
#[derive(Clone, Debug, PartialEq)]
pub struct AdaptiveResume {
    pub tile_errors: Vec<f32>,
    pub next_check: u32,
    pub stats: AdaptiveStats,
}

/// `TileParams` in shaders/film/adaptive.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
struct GpuTileParams {
    width: u32,
    height: u32,
    tiles_x: u32,
    tiles_y: u32,
    threshold: f32,
    image_goal: u32,
    spp: u32,
    added: u32,
}

/// The GPU side of adaptive sampling for one film.
pub struct AdaptiveSampler {
    pub settings: AdaptiveSettings,
    width: u32,
    height: u32,
    tiles_x: u32,
    tiles_y: u32,
    params: wgpu::Buffer,
    tile_error: wgpu::Buffer,
    listed: wgpu::Buffer,
    tile_samples: wgpu::Buffer,
    /// `listed` and `tile_error` as a check left them, for the CPU.
    check_readback: wgpu::Buffer,
    /// The pixels still sampled, tile by tile (group 2, binding 1 of the passes).
    pub active_pixel_list: wgpu::Buffer,
    group: wgpu::BindGroup,
    tile_errors: wgpu::ComputePipeline,
    list_tiles: wgpu::ComputePipeline,
    list_pixels: wgpu::ComputePipeline,
    /// The spp at which the next check runs.
    next_check: u32,
    /// The tiles' estimates at the last check, and the threshold it used.
    last_errors: Vec<f32>,
    threshold_in_use: f32,
    last_check_spp: u32,
    /// Pixels of each tile (the image's edge tiles have fewer).
    tile_pixels: Vec<u32>,
    pub stats: AdaptiveStats,
}

impl AdaptiveSampler {
    pub fn new(ctx: &GpuContext, film: &Film, settings: AdaptiveSettings) -> Result<Self> {
        let (width, height) = (film.width, film.height);
        let (tiles_x, tiles_y) = (
            width.div_ceil(settings.tile),
            height.div_ceil(settings.tile),
        );
        let tiles = (tiles_x * tiles_y) as u64;
        let storage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC;
        let buffer = |label: &str, size: u64, usage: wgpu::BufferUsages| {
            ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage,
                mapped_at_creation: false,
            })
        };
        let params = buffer(
            "adaptive params",
            std::mem::size_of::<GpuTileParams>() as u64,
            wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        );
        let tile_error = buffer(
            "tile errors",
            tiles * 4,
            storage | wgpu::BufferUsages::COPY_DST,
        );
        let tile_base = buffer("tile bases", tiles * 4, storage);
        let listed = buffer("listed", LISTED_BYTES, storage);
        let tile_samples = buffer(
            "tile samples",
            tiles * 4,
            storage | wgpu::BufferUsages::COPY_DST,
        );
        let check_readback = buffer(
            "adaptive check readback",
            LISTED_BYTES + tiles * 4,
            wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        );
        let active_pixel_list = buffer("active pixels", width as u64 * height as u64 * 4, storage);
        let layout = ctx
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("adaptive"),
                entries: &[
                    uniform_entry(0),
                    storage_entry(1, true),
                    storage_entry(2, true),
                    storage_entry(3, false),
                    storage_entry(4, false),
                    storage_entry(5, false),
                    storage_entry(6, false),
                    storage_entry(7, false),
                ],
            });
        let (sum, sum_sq) = film.sums();
        let group = bind_buffers(
            &ctx.device,
            "adaptive",
            &layout,
            &[
                &params,
                sum,
                sum_sq,
                &tile_error,
                &tile_base,
                &listed,
                &active_pixel_list,
                &tile_samples,
            ],
        );
        let pipeline_layout = ctx
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("adaptive"),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
        let defs = tile_defs(settings.tile);
        let pipeline = |entry: &str| {
            compute_pipeline(&ctx.device, &ADAPTIVE_TILES, &defs, entry, &pipeline_layout)
        };
        let mut sampler = AdaptiveSampler {
            settings,
            width,
            height,
            tiles_x,
            tiles_y,
            params,
            tile_error,
            listed,
            tile_samples,
            check_readback,
            active_pixel_list,
            group,
            tile_errors: pipeline("tile_errors")?,
            list_tiles: pipeline("list_tiles")?,
            list_pixels: pipeline("list_pixels")?,
            next_check: settings.min_spp,
            last_errors: Vec::new(),
            threshold_in_use: -1.0,
            last_check_spp: 0,
            tile_pixels: (0..tiles as u32)
                .map(|t| {
                    let side = settings.tile;
                    let w = side.min(width - (t % tiles_x) * side);
                    let h = side.min(height - (t / tiles_x) * side);
                    w * h
                })
                .collect(),
            stats: AdaptiveStats::default(),
        };
        sampler.restart(ctx)?;
        Ok(sampler)
    }

    /// Forgets every estimate (the film was cleared: a camera change):
    /// every pixel is sampled again, tile by tile, until the first check at
    /// `min_spp`. Returns how many pixels that lists.
    pub fn restart(&mut self, ctx: &GpuContext) -> Result<u32> {
        self.next_check = self.settings.min_spp;
        self.last_errors.clear();
        self.threshold_in_use = -1.0;
        self.last_check_spp = 0;
        self.stats = AdaptiveStats {
            tiles: self.tiles_x * self.tiles_y,
            ..Default::default()
        };
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        encoder.clear_buffer(&self.tile_samples, 0, None);
        self.encode_list(ctx, &mut encoder, self.list_params(-1.0, false, 0), true);
        ctx.queue.submit([encoder.finish()]);
        let pixels = self.read_list(ctx)?;
        self.stats.checks = 0;
        Ok(pixels)
    }

    /// The state a checkpoint keeps: the tile estimates of the last check
    /// (the GPU's `tile_error` holds the same; every check reads it back).
    pub fn resume_state(&self) -> AdaptiveResume {
        AdaptiveResume {
            tile_errors: self.last_errors.clone(),
            next_check: self.next_check,
            stats: self.stats,
        }
    }

    /// Lists the pixels the saved estimates chose, as the last check before
    /// the checkpoint did; returns how many. `film` is the restored
    /// accumulation (its per-pixel counts give each tile's samples).
    pub fn resume(
        &mut self,
        ctx: &GpuContext,
        saved: &AdaptiveResume,
        film: &crate::film::FilmSnapshot,
    ) -> Result<u32> {
        anyhow::ensure!(
            saved.tile_errors.len() == (self.tiles_x * self.tiles_y) as usize,
            "the saved adaptive state has {} tiles, the film {}",
            saved.tile_errors.len(),
            self.tiles_x * self.tiles_y
        );
        ctx.queue.write_buffer(
            &self.tile_error,
            0,
            bytemuck::cast_slice(&saved.tile_errors),
        );
        let checks = saved.stats.checks;
        // A tile's whole sample rounds: its pixels' fewest samples.
        let mut tile_samples = vec![u32::MAX; self.tile_pixels.len()];
        for (i, s) in film.sum.iter().enumerate() {
            let (x, y) = (i as u32 % self.width, i as u32 / self.width);
            let side = self.settings.tile;
            let tile = ((y / side) * self.tiles_x + x / side) as usize;
            tile_samples[tile] = tile_samples[tile].min(s[3] as u32);
        }
        ctx.queue
            .write_buffer(&self.tile_samples, 0, bytemuck::cast_slice(&tile_samples));
        self.last_check_spp = tile_samples.iter().copied().max().unwrap_or(0);
        let params = self.list_params(
            self.settings.noise_threshold,
            self.settings.goal == AdaptiveGoal::Image,
            0,
        );
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        self.encode_list(ctx, &mut encoder, params, false);
        ctx.queue.submit([encoder.finish()]);
        let pixels = self.read_list(ctx)?;
        self.next_check = saved.next_check;
        self.stats = AdaptiveStats {
            active_pixels: pixels,
            checks,
            ..saved.stats
        };
        Ok(pixels)
    }

    /// The tiles the last check left sampling.
    pub fn active_tiles(&self) -> ActiveTiles {
        let mut bits = vec![0u8; self.last_errors.len().div_ceil(8)];
        for (i, &e) in self.last_errors.iter().enumerate() {
            if e > self.threshold_in_use {
                bits[i / 8] |= 1 << (i % 8);
            }
        }
        ActiveTiles {
            tile: self.settings.tile,
            tiles_x: self.tiles_x,
            tiles_y: self.tiles_y,
            bits,
        }
    }

    /// The sample count of the next check.
    pub fn next_check(&self) -> u32 {
        self.next_check
    }

    /// Whether a check is due once every active pixel has `spp` samples.
    pub fn due(&self, spp: u32) -> bool {
        spp >= self.next_check && self.stats.active_pixels > 0
    }

    /// Encodes the check due at `spp` (`due`) after the passes in `encoder`,
    /// so it runs in their submission and costs no wait of its own: it
    /// estimates every tile's error and lists the pixels of the tiles above
    /// the threshold. `finish_check` reads the result once submitted. The
    /// next check comes after a fifth more samples.
    pub fn encode_check(&mut self, ctx: &GpuContext, encoder: &mut wgpu::CommandEncoder, spp: u32) {
        self.next_check = (spp + spp.div_ceil(5)).max(spp + 1);
        let added = spp.saturating_sub(self.last_check_spp);
        self.last_check_spp = spp;
        let params = self.list_params(
            self.settings.noise_threshold,
            self.settings.goal == AdaptiveGoal::Image,
            added,
        );
        self.encode_list(ctx, encoder, params, true);
    }

    /// What the check `encode_check` submitted listed: returns the pixels
    /// later passes cover.
    pub fn finish_check(&mut self, ctx: &GpuContext) -> Result<u32> {
        self.read_list(ctx)
    }

    fn list_params(&self, threshold: f32, image_goal: bool, added: u32) -> GpuTileParams {
        GpuTileParams {
            width: self.width,
            height: self.height,
            tiles_x: self.tiles_x,
            tiles_y: self.tiles_y,
            threshold,
            image_goal: image_goal as u32,
            spp: self.last_check_spp,
            added,
        }
    }

    /// Adds a pass's pixel-samples to the count spent.
    pub fn record(&mut self, pixel_samples: u64) {
        self.stats.samples_spent += pixel_samples;
    }

    /// Encodes the listing of the pixels of the tiles above the threshold
    /// `params` gives, estimating the tiles' errors first (`estimate`) or
    /// taking those in the buffer, and the copy of the result for `read_list`.
    fn encode_list(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        params: GpuTileParams,
        estimate: bool,
    ) {
        ctx.queue
            .write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("adaptive check"),
                timestamp_writes: None,
            });
            pass.set_bind_group(0, &self.group, &[]);
            if estimate {
                pass.set_pipeline(&self.tile_errors);
                pass.dispatch_workgroups(self.tiles_x, self.tiles_y, 1);
            }
            pass.set_pipeline(&self.list_tiles);
            pass.dispatch_workgroups(1, 1, 1);
            pass.set_pipeline(&self.list_pixels);
            pass.dispatch_workgroups(self.tiles_x, self.tiles_y, 1);
        }
        let tiles = (self.tiles_x * self.tiles_y) as u64;
        encoder.copy_buffer_to_buffer(&self.listed, 0, &self.check_readback, 0, LISTED_BYTES);
        encoder.copy_buffer_to_buffer(
            &self.tile_error,
            0,
            &self.check_readback,
            LISTED_BYTES,
            tiles * 4,
        );
    }

    /// Reads what the submitted `encode_list` left: the pixels and tiles
    /// listed, the threshold that chose them and every tile's estimate.
    fn read_list(&mut self, ctx: &GpuContext) -> Result<u32> {
        let data = map_read(ctx, &self.check_readback)?;
        let (listed, errors) = data.split_at(LISTED_BYTES as usize);
        let listed: Vec<u32> = bytemuck::pod_collect_to_vec(listed);
        let errors: Vec<f32> = bytemuck::pod_collect_to_vec(errors);
        self.stats.active_pixels = listed[0];
        self.stats.active_tiles = listed[1];
        self.stats.estimated_rel_mse = self.weighted_error(&errors);
        self.stats.checks += 1;
        self.last_errors = errors;
        self.threshold_in_use = f32::from_bits(listed[2]);
        Ok(listed[0])
    }

    /// The tiles' estimates weighted by their pixels (edge tiles are smaller).
    fn weighted_error(&self, errors: &[f32]) -> f64 {
        let sum: f64 = errors
            .iter()
            .zip(&self.tile_pixels)
            .map(|(&e, &w)| e as f64 * w as f64)
            .sum();
        sum / (self.width as f64 * self.height as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_and_constants_match_the_shader() {
        let wgsl = crate::gpu::reflect::Reflected::compose(&ADAPTIVE_TILES, &tile_defs(8));
        assert_eq!(
            wgsl.struct_layout(None, "TileParams"),
            crate::rust_layout!(GpuTileParams {
                width,
                height,
                tiles_x,
                tiles_y,
                threshold,
                image_goal,
                spp,
                added,
            })
        );
        wgsl.assert_constants(None, &[("TILE", 8)]);
    }

    #[test]
    fn goals_parse_by_name() {
        assert_eq!("image".parse::<AdaptiveGoal>(), Ok(AdaptiveGoal::Image));
        assert_eq!("tiles".parse::<AdaptiveGoal>(), Ok(AdaptiveGoal::Tiles));
        assert!(
            "pixels"
                .parse::<AdaptiveGoal>()
                .unwrap_err()
                .contains("`pixels`")
        );
    }

    #[test]
    fn settings_are_checked() {
        let ok = AdaptiveSettings {
            noise_threshold: 1e-3,
            min_spp: 16,
            goal: AdaptiveGoal::Tiles,
            tile: DEFAULT_TILE,
        };
        assert!(ok.validate().is_ok());
        assert!(AdaptiveSettings { tile: 8, ..ok }.validate().is_ok());
        for bad in [
            AdaptiveSettings {
                noise_threshold: 0.0,
                ..ok
            },
            AdaptiveSettings {
                noise_threshold: f32::NAN,
                ..ok
            },
            AdaptiveSettings { min_spp: 1, ..ok },
            AdaptiveSettings { tile: 12, ..ok },
            AdaptiveSettings { tile: 32, ..ok },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }
}
