//! Denoising of a render's current accumulation, guided by its auxiliary
//! images (albedo, normal, depth) and the per-pixel variance the film keeps.

pub mod atrous;
pub mod oidn;

pub use atrous::{Atrous, AtrousSettings};

/// Which denoiser `caustic render --denoise` runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DenoiserKind {
    #[default]
    None,
    /// The built-in edge-avoiding a-trous wavelet filter on the GPU.
    Atrous,
    /// Intel Open Image Denoise at a quality, where its library loads.
    Oidn(oidn::Quality),
}

impl DenoiserKind {
    /// `none`, `atrous`, `oidn` (balanced) or `oidn:fast|balanced|high`.
    pub fn parse(s: &str) -> anyhow::Result<Self> {
        Ok(match s.split_once(':') {
            None if s == "none" => DenoiserKind::None,
            None if s == "atrous" => DenoiserKind::Atrous,
            None if s == "oidn" => DenoiserKind::Oidn(oidn::Quality::default()),
            Some(("oidn", quality)) => DenoiserKind::Oidn(oidn::Quality::parse(quality)?),
            _ => {
                anyhow::bail!("the denoiser must be none, atrous, oidn or oidn:QUALITY, not `{s}`")
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn denoiser_names_parse() {
        assert_eq!(DenoiserKind::parse("atrous").unwrap(), DenoiserKind::Atrous);
        assert_eq!(
            DenoiserKind::parse("oidn").unwrap(),
            DenoiserKind::Oidn(oidn::Quality::Balanced)
        );
        assert_eq!(
            DenoiserKind::parse("oidn:high").unwrap(),
            DenoiserKind::Oidn(oidn::Quality::High)
        );
        for bad in ["oidn:best", "atrous:fast", "blur", ""] {
            assert!(DenoiserKind::parse(bad).is_err(), "{bad}");
        }
    }
}
