//! The front end's film of a cluster job: the units' sums added in f64.
//! Each unit's sums are f32 (as a single-process film's are); adding them
//! in f64 makes the merged image independent, to far below f32 resolution,
//! of the order units arrive in and of how they were cut.

use super::accumulation::{CODEC, Codec, pack, unpack};
use crate::film::FilmSnapshot;
use crate::output::Image;
use anyhow::{Result, ensure};

/// Version 1 deflates, version 2 uses the accumulations' codec; both read.
const MAGIC_DEFLATE: &[u8; 8] = b"CAUSFLM1";
const MAGIC_ZSTD: &[u8; 8] = b"CAUSFLM2";

#[derive(Clone, Debug, PartialEq)]
pub struct MergedFilm {
    pub width: u32,
    pub height: u32,
    sum: Vec<[f64; 4]>,
    sum_sq: Vec<[f64; 4]>,
    aov: Vec<[f64; 4]>,
}

fn widen(v: &[[f32; 4]]) -> impl Iterator<Item = [f64; 4]> + '_ {
    v.iter().map(|p| p.map(f64::from))
}

fn narrow(v: &[[f64; 4]]) -> Vec<[f32; 4]> {
    v.iter().map(|p| p.map(|c| c as f32)).collect()
}

impl MergedFilm {
    pub fn new(width: u32, height: u32) -> Self {
        let n = width as usize * height as usize;
        MergedFilm {
            width,
            height,
            sum: vec![[0.0; 4]; n],
            sum_sq: vec![[0.0; 4]; n],
            aov: vec![[0.0; 4]; 2 * n],
        }
    }

    /// Adds a unit's film, which must be of this size (Accumulation::decode
    /// checked it), on every core: at large images this sum is the front
    /// end's one serial step per unit.
    pub fn add(&mut self, unit: &FilmSnapshot) {
        assert_eq!((unit.width, unit.height), (self.width, self.height));
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        let chunk = self.sum.len().div_ceil(threads).max(4096);
        std::thread::scope(|scope| {
            for (into, from, chunk) in [
                (&mut self.sum, &unit.sum, chunk),
                (&mut self.sum_sq, &unit.sum_sq, chunk),
                (&mut self.aov, &unit.aov, 2 * chunk),
            ] {
                for (a, b) in into.chunks_mut(chunk).zip(from.chunks(chunk)) {
                    scope.spawn(move || {
                        for (a, b) in a.iter_mut().zip(widen(b)) {
                            for c in 0..4 {
                                a[c] += b[c];
                            }
                        }
                    });
                }
            }
        });
    }

    /// The film as a single-process job holds it (f32), for the denoiser,
    /// the checkpoints on disk and the image.
    pub fn snapshot(&self) -> FilmSnapshot {
        FilmSnapshot {
            width: self.width,
            height: self.height,
            sum: narrow(&self.sum),
            sum_sq: narrow(&self.sum_sq),
            aov: narrow(&self.aov),
        }
    }

    pub fn mean(&self) -> Image {
        self.mean_with(&[])
    }

    /// The image of this film and `more` films of its size added (a
    /// viewer's frame of films not yet merged).
    pub fn mean_with(&self, more: &[&FilmSnapshot]) -> Image {
        assert!(
            more.iter()
                .all(|f| (f.width, f.height) == (self.width, self.height))
        );
        let pixels = (0..self.sum.len())
            .map(|i| {
                let mut s = self.sum[i];
                for film in more {
                    for (c, v) in s.iter_mut().zip(film.sum[i]) {
                        *c += f64::from(v);
                    }
                }
                let n = s[3].max(1.0);
                [(s[0] / n) as f32, (s[1] / n) as f32, (s[2] / n) as f32]
            })
            .collect();
        Image::new(self.width, self.height, pixels)
    }

    /// The cluster checkpoint: the f64 sums, packed.
    pub fn encode(&self) -> Vec<u8> {
        let mut raw = Vec::with_capacity(self.sum.len() * 128);
        for plane in [&self.sum, &self.sum_sq, &self.aov] {
            raw.extend_from_slice(bytemuck::cast_slice(plane));
        }
        let mut out = match CODEC {
            Codec::Deflate => MAGIC_DEFLATE.to_vec(),
            Codec::Zstd(_) | Codec::Ranges(_) => MAGIC_ZSTD.to_vec(),
        };
        out.extend_from_slice(&self.width.to_le_bytes());
        out.extend_from_slice(&self.height.to_le_bytes());
        out.extend_from_slice(&pack(&raw, 8, CODEC));
        out
    }

    pub fn decode(bytes: &[u8], width: u32, height: u32) -> Result<Self> {
        let codec = match bytes.get(..8) {
            Some(m) if bytes.len() >= 16 && m == MAGIC_DEFLATE => Codec::Deflate,
            Some(m) if bytes.len() >= 16 && m == MAGIC_ZSTD => Codec::Zstd(0),
            _ => anyhow::bail!("not a cluster checkpoint"),
        };
        let w = u32::from_le_bytes(bytes[8..12].try_into()?);
        let h = u32::from_le_bytes(bytes[12..16].try_into()?);
        ensure!(
            (w, h) == (width, height),
            "the checkpoint is {w}x{h}, the job {width}x{height}"
        );
        let n = width as usize * height as usize;
        let raw = unpack(&bytes[16..], 8, n * 128, codec)?;
        let values: Vec<[f64; 4]> = bytemuck::pod_collect_to_vec(&raw);
        Ok(MergedFilm {
            width,
            height,
            sum: values[..n].to_vec(),
            sum_sq: values[n..2 * n].to_vec(),
            aov: values[2 * n..].to_vec(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit(seed: u32, width: u32, height: u32) -> FilmSnapshot {
        let n = (width * height) as usize;
        let v = |i: usize, k: u32| {
            let x =
                ((i as u32).wrapping_mul(2654435761) ^ (seed * 40503 + k)) as f32 / u32::MAX as f32;
            [x * 1e3, x, x * 1e-3, 4.0]
        };
        FilmSnapshot {
            width,
            height,
            sum: (0..n).map(|i| v(i, 0)).collect(),
            sum_sq: (0..n).map(|i| v(i, 1)).collect(),
            aov: (0..2 * n).map(|i| v(i, 2)).collect(),
        }
    }

    /// Units merged in any order give the same f32 image.
    #[test]
    fn the_merge_does_not_depend_on_arrival_order() {
        let units: Vec<_> = (0..16).map(|s| unit(s, 9, 7)).collect();
        let mut forward = MergedFilm::new(9, 7);
        units.iter().for_each(|u| forward.add(u));
        let mut backward = MergedFilm::new(9, 7);
        units.iter().rev().for_each(|u| backward.add(u));
        let mut shuffled = MergedFilm::new(9, 7);
        for i in [3, 9, 0, 15, 1, 7, 12, 4, 2, 14, 8, 5, 11, 6, 13, 10] {
            shuffled.add(&units[i]);
        }
        assert_eq!(forward.snapshot(), backward.snapshot());
        assert_eq!(forward.snapshot(), shuffled.snapshot());
        assert_eq!(forward.mean().pixels, shuffled.mean().pixels);
    }

    #[test]
    fn checkpoints_round_trip_and_refuse_other_sizes() {
        let mut film = MergedFilm::new(5, 3);
        film.add(&unit(1, 5, 3));
        let bytes = film.encode();
        assert_eq!(MergedFilm::decode(&bytes, 5, 3).unwrap(), film);
        assert!(MergedFilm::decode(&bytes, 3, 5).is_err());
        assert!(MergedFilm::decode(&bytes[..bytes.len() - 3], 5, 3).is_err());
    }
}
