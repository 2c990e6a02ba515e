//! A work unit's result on the wire: the film's radiance sums, sums of
//! squares and AOV sums for a range of samples, compressed (each value's
//! bytes split into planes, then deflate: float images compress several
//! times better that way) and checked on arrival against what the unit
//! asked for, so a corrupted, truncated or mismatched one is refused, never
//! merged.

use crate::film::FilmSnapshot;
use anyhow::{Context, Result, bail, ensure};
use flate2::Compression;
use std::io::{Read, Write};

const MAGIC: &[u8; 8] = b"CAUSACC1";
const HEADER: usize = 8 + 4 * 4 + 32;

/// The samples [first, end) of every pixel of a `width` x `height` image.
#[derive(Clone, Debug, PartialEq)]
pub struct Accumulation {
    pub samples: (u32, u32),
    pub film: FilmSnapshot,
}

impl Accumulation {
    pub fn encode(&self) -> Vec<u8> {
        let f = &self.film;
        let mut raw = Vec::with_capacity(f.sum.len() * 64);
        for plane in [&f.sum, &f.sum_sq, &f.aov] {
            raw.extend_from_slice(bytemuck::cast_slice(plane));
        }
        let mut out = Vec::with_capacity(HEADER + raw.len() / 2);
        out.extend_from_slice(MAGIC);
        for v in [f.width, f.height, self.samples.0, self.samples.1] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(ring::digest::digest(&ring::digest::SHA256, &raw).as_ref());
        out.extend_from_slice(&pack(&raw, 4));
        out
    }

    /// Decodes `bytes`, which must hold `samples` of a `width` x `height`
    /// image: every pixel's sample count is checked, and every value is finite.
    pub fn decode(bytes: &[u8], width: u32, height: u32, samples: (u32, u32)) -> Result<Self> {
        ensure!(
            bytes.len() >= HEADER && &bytes[..8] == MAGIC,
            "not an accumulation ({} bytes, no header)",
            bytes.len()
        );
        let word = |i: usize| u32::from_le_bytes(bytes[8 + 4 * i..12 + 4 * i].try_into().unwrap());
        let (w, h, s0, s1) = (word(0), word(1), word(2), word(3));
        ensure!(
            (w, h) == (width, height),
            "the accumulation is {w}x{h}, the job {width}x{height}"
        );
        ensure!(
            (s0, s1) == samples,
            "the accumulation holds samples [{s0}, {s1}), the unit was [{}, {})",
            samples.0,
            samples.1
        );
        let pixels = width as usize * height as usize;
        let raw = unpack(&bytes[HEADER..], 4, pixels * 64).context("the accumulation's data")?;
        let digest = ring::digest::digest(&ring::digest::SHA256, &raw);
        ensure!(
            digest.as_ref() == &bytes[24..56],
            "the accumulation's checksum does not match its data"
        );
        let values: &[[f32; 4]] = bytemuck::cast_slice(&raw);
        let (sum, rest) = values.split_at(pixels);
        let (sum_sq, aov) = rest.split_at(pixels);
        let n = (s1 - s0) as f32;
        if let Some(i) = sum.iter().position(|s| s[3] != n) {
            bail!(
                "pixel {i} holds {} samples, the unit {}",
                sum[i][3],
                s1 - s0
            );
        }
        if values.iter().flatten().any(|v| !v.is_finite()) {
            bail!("the accumulation holds non-finite values");
        }
        Ok(Accumulation {
            samples,
            film: FilmSnapshot {
                width,
                height,
                sum: sum.to_vec(),
                sum_sq: sum_sq.to_vec(),
                aov: aov.to_vec(),
            },
        })
    }
}

/// Splits `raw` (values of `width` bytes) into byte planes and deflates them.
pub fn pack(raw: &[u8], width: usize) -> Vec<u8> {
    let count = raw.len() / width;
    let mut planes = vec![0u8; raw.len()];
    for (i, value) in raw.chunks_exact(width).enumerate() {
        for (b, byte) in value.iter().enumerate() {
            planes[b * count + i] = *byte;
        }
    }
    let mut encoder = flate2::write::DeflateEncoder::new(Vec::new(), Compression::fast());
    encoder.write_all(&planes).expect("writing to a Vec");
    encoder.finish().expect("writing to a Vec")
}

/// Inverts `pack`; the data must inflate to exactly `expected` bytes.
pub fn unpack(packed: &[u8], width: usize, expected: usize) -> Result<Vec<u8>> {
    let mut planes = Vec::with_capacity(expected);
    // One byte past the expected size tells an overlong stream from a full one.
    flate2::read::DeflateDecoder::new(packed)
        .take(expected as u64 + 1)
        .read_to_end(&mut planes)
        .context("corrupted compressed data")?;
    ensure!(
        planes.len() == expected,
        "the data inflates to {} bytes, {expected} expected (truncated or the wrong size)",
        planes.len()
    );
    let count = expected / width;
    let mut raw = vec![0u8; expected];
    for (i, value) in raw.chunks_exact_mut(width).enumerate() {
        for (b, byte) in value.iter_mut().enumerate() {
            *byte = planes[b * count + i];
        }
    }
    Ok(raw)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(width: u32, height: u32, samples: (u32, u32)) -> Accumulation {
        let n = (width * height) as usize;
        let spp = (samples.1 - samples.0) as f32;
        let value = |i: usize, k: f32| [i as f32 * 0.37 + k, 1.5, k * 0.1, spp];
        Accumulation {
            samples,
            film: FilmSnapshot {
                width,
                height,
                sum: (0..n).map(|i| value(i, 1.0)).collect(),
                sum_sq: (0..n).map(|i| value(i, 2.0)).collect(),
                aov: (0..2 * n).map(|i| value(i, 3.0)).collect(),
            },
        }
    }

    #[test]
    fn round_trips_exactly() {
        let a = sample(7, 5, (4, 9));
        let bytes = a.encode();
        assert!(
            bytes.len() < 7 * 5 * 64,
            "compressed: {} bytes",
            bytes.len()
        );
        assert_eq!(Accumulation::decode(&bytes, 7, 5, (4, 9)).unwrap(), a);
    }

    /// Every way an accumulation can be wrong is refused with its reason.
    #[test]
    fn refuses_what_the_unit_did_not_ask_for() {
        let a = sample(7, 5, (4, 9));
        let bytes = a.encode();
        let err =
            |b: &[u8], w, h, s| format!("{:#}", Accumulation::decode(b, w, h, s).unwrap_err());
        assert!(err(&bytes, 8, 5, (4, 9)).contains("is 7x5, the job 8x5"));
        assert!(err(&bytes, 7, 5, (0, 9)).contains("samples [4, 9)"));
        assert!(err(&bytes[..bytes.len() - 9], 7, 5, (4, 9)).contains("the accumulation's data"));
        assert!(err(b"{\"job\": 1}", 7, 5, (4, 9)).contains("not an accumulation"));
        let mut flipped = bytes.clone();
        flipped[30] ^= 0x40;
        assert!(err(&flipped, 7, 5, (4, 9)).contains("checksum"));
        let mut garbage = bytes.clone();
        let last = garbage.len() - 20;
        garbage[last..].fill(0xAB);
        assert!(!err(&garbage, 7, 5, (4, 9)).is_empty());
        let mut short = a.clone();
        short.film.sum[3][3] = 4.0;
        assert!(err(&short.encode(), 7, 5, (4, 9)).contains("pixel 3 holds 4 samples"));
        let mut nan = a.clone();
        nan.film.aov[1][2] = f32::NAN;
        assert!(err(&nan.encode(), 7, 5, (4, 9)).contains("non-finite"));
    }
}
