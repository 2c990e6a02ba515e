//! The environment: its parameters (a constant colour or a map) and, for
//! a map, its texels and the distribution next-event estimation samples.

use crate::scene::{Environment, EnvironmentMap};
use bytemuck::{Pod, Zeroable};

pub const ENV_CONSTANT: u32 = 0;
pub const ENV_MAP: u32 = 1;

/// `Environment` in shaders/environment.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct GpuEnvironment {
    pub color: [f32; 3],
    pub kind: u32,
    pub rotation: f32,
    pub width: u32,
    pub height: u32,
    pub sampled: u32,
}

impl GpuEnvironment {
    pub fn constant(color: glam::Vec3) -> Self {
        GpuEnvironment {
            color: color.to_array(),
            kind: ENV_CONSTANT,
            rotation: 0.0,
            width: 0,
            height: 0,
            sampled: 0,
        }
    }

    /// The map's parameters; its texels and CDFs are in the scene buffers.
    /// `sampled`: light-sample it in next-event estimation.
    pub fn map(map: &EnvironmentMap, sampled: bool) -> Self {
        GpuEnvironment {
            color: [map.intensity; 3],
            kind: ENV_MAP,
            rotation: map.rotation_degrees.to_radians(),
            width: map.width,
            height: map.height,
            sampled: sampled as u32,
        }
    }
}

/// The map's texels and the piecewise-constant distribution that samples
/// them in proportion to max(rgb) * sin(theta) (the solid angle of a texel
/// row), as shaders/environment.wgsl reads it: the marginal CDF over rows,
/// then every row's conditional CDF, all inclusive and ending at exactly 1.
pub fn environment_distribution(map: &EnvironmentMap) -> (Vec<[f32; 4]>, Vec<f32>) {
    let (w, h) = (map.width as usize, map.height as usize);
    let texels: Vec<[f32; 4]> = map.texels.iter().map(|t| [t[0], t[1], t[2], 0.0]).collect();
    let mut cdf = vec![0.0f32; h + w * h];
    let mut row_weights = vec![0.0f64; h];
    for y in 0..h {
        let sin_theta = (std::f64::consts::PI * (y as f64 + 0.5) / h as f64).sin();
        let row = &map.texels[y * w..(y + 1) * w];
        let weights: Vec<f64> = row
            .iter()
            .map(|t| t.iter().copied().fold(0.0f32, f32::max) as f64 * sin_theta)
            .collect();
        let total: f64 = weights.iter().sum();
        row_weights[y] = total;
        let conditional = &mut cdf[h + y * w..h + (y + 1) * w];
        let mut running = 0.0;
        for (x, wgt) in weights.iter().enumerate() {
            // A black row is sampled uniformly; it is never picked anyway.
            running += if total > 0.0 {
                wgt / total
            } else {
                1.0 / w as f64
            };
            conditional[x] = running as f32;
        }
        conditional[w - 1] = 1.0;
    }
    let total: f64 = row_weights.iter().sum();
    let mut running = 0.0;
    for y in 0..h {
        running += if total > 0.0 {
            row_weights[y] / total
        } else {
            1.0 / h as f64
        };
        cdf[y] = running as f32;
    }
    cdf[h - 1] = 1.0;
    (texels, cdf)
}

/// The environment's texels and CDF for the scene buffers; one element
/// each without a map (wgpu rejects empty buffers).
pub(super) fn lay_out(environment: &Environment) -> (Vec<[f32; 4]>, Vec<f32>) {
    match environment {
        Environment::Map(map) => environment_distribution(map),
        _ => (vec![[0.0; 4]], vec![1.0]),
    }
}
