//! Denoising of a render's current accumulation, guided by its auxiliary
//! images (albedo, normal, depth) and the per-pixel variance the film keeps.

pub mod atrous;
pub mod oidn;

pub use atrous::{Atrous, AtrousSettings};

/// Which denoiser `caustic render --denoise` runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum DenoiserKind {
    #[default]
    None,
    /// The built-in edge-avoiding a-trous wavelet filter on the GPU.
    Atrous,
    /// Intel Open Image Denoise, where its library loads.
    Oidn,
}
