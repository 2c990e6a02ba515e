//! A worker's film on the wire: the radiance sums, sums of squares and AOV
//! sums of the sample ranges it holds, compressed (each value's bytes split
//! into planes, then zstd: float images compress several times better that
//! way) and checked on arrival against what the report claims, so a
//! corrupted, truncated or mismatched one is refused, never merged.
//! Version 3 carries a set of ranges; versions 1 (deflate) and 2 (one range)
//! still decode, so an older worker's accumulations merge during an upgrade.

use super::unit::RangeSet;
use crate::film::FilmSnapshot;
use anyhow::{Context, Result, bail, ensure};
use flate2::Compression;
use std::io::{Read, Write};

const MAGIC_DEFLATE: &[u8; 8] = b"CAUSACC1";
const MAGIC_ZSTD: &[u8; 8] = b"CAUSACC2";
const MAGIC_RANGES: &[u8; 8] = b"CAUSACC3";
const HEADER_V1: usize = 8 + 4 * 4 + 32;
const HEADER_V2: usize = 8 + 4 * 4;
/// Ranges one accumulation may list (a film holds at most a job's units).
const MAX_RANGES: usize = 1 << 16;

/// How an accumulation's byte planes are compressed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Codec {
    /// Version 1: deflate at its fastest level.
    Deflate,
    /// Version 2: zstd at this level, one range.
    Zstd(i32),
    /// Version 3: zstd at this level, a set of ranges.
    Ranges(i32),
}

/// What accumulations are written with: docs/benchmarks.md, "The
/// accumulation codec", measured it against deflate on real films.
pub const CODEC: Codec = Codec::Ranges(1);

impl Codec {
    fn magic(self) -> &'static [u8; 8] {
        match self {
            Codec::Deflate => MAGIC_DEFLATE,
            Codec::Zstd(_) => MAGIC_ZSTD,
            Codec::Ranges(_) => MAGIC_RANGES,
        }
    }

    fn of_magic(magic: &[u8]) -> Option<Codec> {
        if magic == MAGIC_DEFLATE {
            Some(Codec::Deflate)
        } else if magic == MAGIC_ZSTD {
            Some(Codec::Zstd(0))
        } else if magic == MAGIC_RANGES {
            Some(Codec::Ranges(0))
        } else {
            None
        }
    }
}

/// The samples `ranges` of every pixel of a `width` x `height` image.
#[derive(Clone, Debug, PartialEq)]
pub struct Accumulation {
    pub ranges: RangeSet,
    pub film: FilmSnapshot,
}

impl Accumulation {
    pub fn encode(&self) -> Vec<u8> {
        self.encode_with(CODEC)
    }

    /// The compressed data of `film` as `encode` writes it after the
    /// header: the fleet simulator compresses a replayed film once.
    pub fn encode_body(film: &FilmSnapshot) -> Vec<u8> {
        let parts: [&[u8]; 3] = [
            bytemuck::cast_slice(&film.sum),
            bytemuck::cast_slice(&film.sum_sq),
            bytemuck::cast_slice(&film.aov),
        ];
        pack_parts(&parts, 4, CODEC)
    }

    /// `encode` of an accumulation of `ranges` whose data `encode_body`
    /// compressed before.
    pub fn encode_with_body(width: u32, height: u32, ranges: &RangeSet, body: &[u8]) -> Vec<u8> {
        let all: Vec<(u32, u32)> = ranges.iter().collect();
        let mut out = Vec::with_capacity(header_len(CODEC, all.len()) + body.len());
        out.extend_from_slice(CODEC.magic());
        for v in [width, height, all.len() as u32] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for (a, b) in &all {
            out.extend_from_slice(&a.to_le_bytes());
            out.extend_from_slice(&b.to_le_bytes());
        }
        out.extend_from_slice(body);
        out
    }

    /// Versions 1 and 2 hold one range: a set of several needs version 3.
    pub fn encode_with(&self, codec: Codec) -> Vec<u8> {
        let f = &self.film;
        let parts: [&[u8]; 3] = [
            bytemuck::cast_slice(&f.sum),
            bytemuck::cast_slice(&f.sum_sq),
            bytemuck::cast_slice(&f.aov),
        ];
        let raw_len: usize = parts.iter().map(|p| p.len()).sum();
        let mut out = Vec::with_capacity(HEADER_V1 + raw_len / 3);
        out.extend_from_slice(codec.magic());
        let ranges: Vec<(u32, u32)> = self.ranges.iter().collect();
        if let Codec::Ranges(_) = codec {
            for v in [f.width, f.height, ranges.len() as u32] {
                out.extend_from_slice(&v.to_le_bytes());
            }
            for (a, b) in &ranges {
                out.extend_from_slice(&a.to_le_bytes());
                out.extend_from_slice(&b.to_le_bytes());
            }
        } else {
            assert_eq!(ranges.len(), 1, "versions 1 and 2 carry one range");
            for v in [f.width, f.height, ranges[0].0, ranges[0].1] {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        // Version 1 carries a SHA-256 of the data; versions 2 and 3 have
        // zstd's own checksum of it (XXH64), far cheaper, in its frame.
        if codec == Codec::Deflate {
            let mut digest = ring::digest::Context::new(&ring::digest::SHA256);
            for part in parts {
                digest.update(part);
            }
            out.extend_from_slice(digest.finish().as_ref());
        }
        out.extend_from_slice(&pack_parts(&parts, 4, codec));
        out
    }

    /// Decodes `bytes`, which must hold `ranges` of a `width` x `height`
    /// image: every pixel's sample count is checked, and every value is finite.
    pub fn decode(bytes: &[u8], width: u32, height: u32, ranges: &RangeSet) -> Result<Self> {
        let codec = bytes
            .get(..8)
            .and_then(Codec::of_magic)
            .filter(|&c| bytes.len() >= header_len(c, 0))
            .with_context(|| format!("not an accumulation ({} bytes, no header)", bytes.len()))?;
        let word = |i: usize| u32::from_le_bytes(bytes[8 + 4 * i..12 + 4 * i].try_into().unwrap());
        let (w, h) = (word(0), word(1));
        ensure!(
            (w, h) == (width, height),
            "the accumulation is {w}x{h}, the job {width}x{height}"
        );
        let (held, data_at) = match codec {
            Codec::Ranges(_) => {
                let n = word(2) as usize;
                ensure!(n <= MAX_RANGES, "the accumulation lists {n} ranges");
                ensure!(
                    bytes.len() >= header_len(codec, n),
                    "the accumulation's list of ranges is truncated"
                );
                let mut held = RangeSet::default();
                for i in 0..n {
                    let (a, b) = (word(3 + 2 * i), word(4 + 2 * i));
                    ensure!(
                        held.insert((a, b)),
                        "the accumulation's ranges overlap or are empty at [{a}, {b})"
                    );
                }
                (held, header_len(codec, n))
            }
            _ => (RangeSet::of((word(2), word(3))), header_len(codec, 1)),
        };
        ensure!(
            held == *ranges,
            "the accumulation holds samples {}, the report claims {}",
            held,
            ranges
        );
        let pixels = width as usize * height as usize;
        let mut sum = vec![[0f32; 4]; pixels];
        let mut sum_sq = vec![[0f32; 4]; pixels];
        let mut aov = vec![[0f32; 4]; 2 * pixels];
        {
            let mut outs: [&mut [u8]; 3] = [
                bytemuck::cast_slice_mut(&mut sum),
                bytemuck::cast_slice_mut(&mut sum_sq),
                bytemuck::cast_slice_mut(&mut aov),
            ];
            unpack_parts(&bytes[data_at..], 4, codec, &mut outs)
                .context("the accumulation's data")?;
            if codec == Codec::Deflate {
                let mut digest = ring::digest::Context::new(&ring::digest::SHA256);
                for part in &outs {
                    digest.update(part);
                }
                ensure!(
                    digest.finish().as_ref() == &bytes[24..56],
                    "the accumulation's checksum does not match its data"
                );
            }
        }
        let n = ranges.total() as f32;
        if let Some(i) = sum.iter().position(|s| s[3] != n) {
            bail!(
                "pixel {i} holds {} samples, the report {}",
                sum[i][3],
                ranges.total()
            );
        }
        let finite = |values: &[[f32; 4]]| values.iter().flatten().all(|v| v.is_finite());
        if !(finite(&sum) && finite(&sum_sq) && finite(&aov)) {
            bail!("the accumulation holds non-finite values");
        }
        Ok(Accumulation {
            ranges: held,
            film: FilmSnapshot {
                width,
                height,
                sum,
                sum_sq,
                aov,
            },
        })
    }
}

/// Bytes before the compressed data: magic, size, samples (version 3: a
/// count and `ranges` pairs), and version 1's SHA-256.
fn header_len(codec: Codec, ranges: usize) -> usize {
    match codec {
        Codec::Deflate => HEADER_V1,
        Codec::Zstd(_) => HEADER_V2,
        Codec::Ranges(_) => 8 + 3 * 4 + 8 * ranges,
    }
}

/// Splits `raw` (values of `width` bytes) into byte planes and compresses them.
pub fn pack(raw: &[u8], width: usize, codec: Codec) -> Vec<u8> {
    pack_parts(&[raw], width, codec)
}

/// `pack` of the concatenation of `parts`, without making it.
fn pack_parts(parts: &[&[u8]], width: usize, codec: Codec) -> Vec<u8> {
    let total: usize = parts.iter().map(|p| p.len()).sum();
    let count = total / width;
    let mut planes = vec![0u8; total];
    let mut i = 0;
    for part in parts {
        for value in part.chunks_exact(width) {
            for (b, byte) in value.iter().enumerate() {
                planes[b * count + i] = *byte;
            }
            i += 1;
        }
    }
    match codec {
        Codec::Deflate => {
            let mut encoder = flate2::write::DeflateEncoder::new(Vec::new(), Compression::fast());
            encoder.write_all(&planes).expect("writing to a Vec");
            encoder.finish().expect("writing to a Vec")
        }
        Codec::Zstd(level) | Codec::Ranges(level) => {
            // Independent frames, one per chunk, compressed on every core:
            // their concatenation is one valid zstd stream, and each
            // frame's header holds its size, so decoding splits it again.
            let frames: Vec<Vec<u8>> = on_every_core(planes.chunks(FRAME_BYTES), |chunk| {
                let mut compressor =
                    zstd::bulk::Compressor::new(level).expect("a zstd level from CODEC");
                compressor
                    .set_parameter(zstd::zstd_safe::CParameter::ChecksumFlag(true))
                    .expect("zstd takes a checksum");
                compressor.compress(chunk).expect("compressing into a Vec")
            });
            frames.concat()
        }
    }
}

/// Bytes of planes per zstd frame: small enough to spread a 1080p film
/// over many cores, large against a frame's header.
const FRAME_BYTES: usize = 4 << 20;

/// `f` of each item, on scoped threads (as many as the machine's cores),
/// in order.
fn on_every_core<I, T>(items: impl Iterator<Item = I>, f: impl Fn(I) -> T + Sync) -> Vec<T>
where
    I: Send,
    T: Send,
{
    let items: Vec<I> = items.collect();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let per_thread = items.len().div_ceil(threads).max(1);
    let mut items = items.into_iter().peekable();
    std::thread::scope(|scope| {
        let mut handles = Vec::new();
        while items.peek().is_some() {
            let batch: Vec<I> = items.by_ref().take(per_thread).collect();
            let f = &f;
            handles.push(scope.spawn(move || batch.into_iter().map(f).collect::<Vec<T>>()));
        }
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("a codec thread does not panic"))
            .collect()
    })
}

/// The zstd frames of `packed` with their decompressed sizes, if every
/// frame records its size.
fn zstd_frames(packed: &[u8]) -> Option<Vec<(&[u8], usize)>> {
    let mut frames = Vec::new();
    let mut rest = packed;
    while !rest.is_empty() {
        let size = zstd::zstd_safe::find_frame_compressed_size(rest).ok()?;
        let (frame, after) = rest.split_at(size.min(rest.len()));
        let content = zstd::zstd_safe::get_frame_content_size(frame).ok()??;
        frames.push((frame, usize::try_from(content).ok()?));
        rest = after;
    }
    Some(frames)
}

/// Decompresses `packed` into `planes` (its exact size), frame by frame on
/// every core where the frames record their sizes, else as one stream.
fn decompress_zstd(packed: &[u8], expected: usize) -> Result<Vec<u8>> {
    if let Some(frames) = zstd_frames(packed)
        && frames.iter().map(|(_, n)| n).sum::<usize>() == expected
    {
        let mut planes = vec![0u8; expected];
        let mut outs = Vec::with_capacity(frames.len());
        let mut rest = planes.as_mut_slice();
        for (frame, n) in &frames {
            let (out, after) = rest.split_at_mut(*n);
            outs.push((*frame, out));
            rest = after;
        }
        let results = on_every_core(outs.into_iter(), |(frame, out)| {
            let n = out.len();
            zstd::bulk::Decompressor::new()
                .and_then(|mut d| d.decompress_to_buffer(frame, out))
                .ok()
                .filter(|&written| written == n)
        });
        ensure!(
            results.iter().all(Option::is_some),
            "corrupted compressed data"
        );
        return Ok(planes);
    }
    let mut planes = Vec::with_capacity(expected);
    // One byte past the expected size tells an overlong stream from a full one.
    zstd::stream::read::Decoder::new(packed)
        .context("corrupted compressed data")?
        .take(expected as u64 + 1)
        .read_to_end(&mut planes)
        .context("corrupted compressed data")?;
    Ok(planes)
}

/// Inverts `pack`; the data must decompress to exactly `expected` bytes.
pub fn unpack(packed: &[u8], width: usize, expected: usize, codec: Codec) -> Result<Vec<u8>> {
    let mut raw = vec![0u8; expected];
    unpack_parts(packed, width, codec, &mut [&mut raw])?;
    Ok(raw)
}

/// Inverts `pack_parts` into `outs`, whose lengths must add up to exactly
/// what the data decompresses to.
fn unpack_parts(packed: &[u8], width: usize, codec: Codec, outs: &mut [&mut [u8]]) -> Result<()> {
    let expected: usize = outs.iter().map(|o| o.len()).sum();
    let mut planes = Vec::with_capacity(expected);
    // One byte past the expected size tells an overlong stream from a full one.
    match codec {
        Codec::Deflate => {
            flate2::read::DeflateDecoder::new(packed)
                .take(expected as u64 + 1)
                .read_to_end(&mut planes)
                .context("corrupted compressed data")?;
        }
        Codec::Zstd(_) | Codec::Ranges(_) => planes = decompress_zstd(packed, expected)?,
    }
    ensure!(
        planes.len() == expected,
        "the data decompresses to {} bytes, {expected} expected (truncated or the wrong size)",
        planes.len()
    );
    let count = expected / width;
    let mut i = 0;
    for out in outs.iter_mut() {
        for value in out.chunks_exact_mut(width) {
            for (b, byte) in value.iter_mut().enumerate() {
                *byte = planes[b * count + i];
            }
            i += 1;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(width: u32, height: u32, ranges: &[(u32, u32)]) -> Accumulation {
        let n = (width * height) as usize;
        let mut set = RangeSet::default();
        for &r in ranges {
            assert!(set.insert(r));
        }
        let spp = set.total() as f32;
        let value = |i: usize, k: f32| [i as f32 * 0.37 + k, 1.5, k * 0.1, spp];
        Accumulation {
            ranges: set,
            film: FilmSnapshot {
                width,
                height,
                sum: (0..n).map(|i| value(i, 1.0)).collect(),
                sum_sq: (0..n).map(|i| value(i, 2.0)).collect(),
                aov: (0..2 * n).map(|i| value(i, 3.0)).collect(),
            },
        }
    }

    /// Every version round-trips exactly: an accumulation from an older
    /// worker still merges; a set of ranges needs version 3.
    #[test]
    fn round_trips_exactly() {
        let a = sample(7, 5, &[(4, 9)]);
        for codec in [CODEC, Codec::Deflate, Codec::Zstd(3), Codec::Ranges(3)] {
            let bytes = a.encode_with(codec);
            assert_eq!(&bytes[..8], codec.magic());
            assert!(
                bytes.len() < 7 * 5 * 64,
                "{codec:?} compressed: {} bytes",
                bytes.len()
            );
            assert_eq!(
                Accumulation::decode(&bytes, 7, 5, &a.ranges).unwrap(),
                a,
                "{codec:?}"
            );
        }
        let several = sample(7, 5, &[(0, 2), (6, 9), (20, 21)]);
        let bytes = several.encode();
        assert_eq!(
            Accumulation::encode_with_body(
                7,
                5,
                &several.ranges,
                &Accumulation::encode_body(&several.film)
            ),
            bytes,
            "a replayed body is the same accumulation"
        );
        assert_eq!(
            Accumulation::decode(&bytes, 7, 5, &several.ranges).unwrap(),
            several
        );
        let fewer = RangeSet::of((0, 2));
        let e = format!(
            "{:#}",
            Accumulation::decode(&bytes, 7, 5, &fewer).unwrap_err()
        );
        assert!(e.contains("the report claims [0, 2)"), "{e}");
        // A header that lists more ranges than it carries.
        let mut cut = bytes.clone();
        cut[16..20].copy_from_slice(&40_000u32.to_le_bytes());
        assert!(Accumulation::decode(&cut, 7, 5, &several.ranges).is_err());
    }

    /// A film larger than one zstd frame is compressed as several frames
    /// (on every core), which decode frame by frame, and as the one stream
    /// older readers take; a flipped bit in any frame is refused.
    #[test]
    fn large_films_are_several_frames() {
        let (w, h) = (512, 160);
        let a = sample(w, h, &[(0, 3), (8, 9)]);
        let bytes = a.encode();
        let body = &bytes[header_len(CODEC, 2)..];
        let frames = zstd_frames(body).expect("frames with their sizes");
        let planes = (w * h) as usize * 64;
        assert_eq!(frames.len(), planes.div_ceil(FRAME_BYTES));
        assert!(frames.len() >= 2);
        assert_eq!(Accumulation::decode(&bytes, w, h, &a.ranges).unwrap(), a);
        let mut stream = Vec::new();
        zstd::stream::read::Decoder::new(body)
            .unwrap()
            .read_to_end(&mut stream)
            .unwrap();
        assert_eq!(stream.len(), planes, "one zstd stream of every frame");
        let second = frames[0].0.len() + frames[1].0.len() / 2;
        let mut flipped = bytes.clone();
        flipped[header_len(CODEC, 2) + second] ^= 0x08;
        assert!(Accumulation::decode(&flipped, w, h, &a.ranges).is_err());
    }

    /// Every way an accumulation can be wrong is refused with its reason.
    #[test]
    fn refuses_what_the_unit_did_not_ask_for() {
        let a = sample(7, 5, &[(4, 9)]);
        let bytes = a.encode();
        let err = |b: &[u8], w, h, s: (u32, u32)| {
            format!(
                "{:#}",
                Accumulation::decode(b, w, h, &RangeSet::of(s)).unwrap_err()
            )
        };
        assert!(err(&bytes, 8, 5, (4, 9)).contains("is 7x5, the job 8x5"));
        assert!(err(&bytes, 7, 5, (0, 9)).contains("samples [4, 9)"));
        assert!(err(&bytes[..bytes.len() - 9], 7, 5, (4, 9)).contains("the accumulation's data"));
        assert!(err(b"{\"job\": 1}", 7, 5, (4, 9)).contains("not an accumulation"));
        // A flipped bit anywhere in the data: version 1's SHA-256 and
        // version 2's frame checksum both refuse it.
        let v1 = a.encode_with(Codec::Deflate);
        let mut flipped = v1.clone();
        flipped[30] ^= 0x40;
        assert!(err(&flipped, 7, 5, (4, 9)).contains("checksum"));
        for at in [header_len(CODEC, 1) + 6, bytes.len() / 2, bytes.len() - 2] {
            let mut flipped = bytes.clone();
            flipped[at] ^= 0x10;
            assert!(
                Accumulation::decode(&flipped, 7, 5, &a.ranges).is_err(),
                "a flipped bit at byte {at} of {} was taken",
                bytes.len()
            );
        }
        let mut garbage = bytes.clone();
        let last = garbage.len() - 20;
        garbage[last..].fill(0xAB);
        assert!(!err(&garbage, 7, 5, (4, 9)).is_empty());
        let mut short = a.clone();
        short.film.sum[3][3] = 4.0;
        assert!(
            err(&short.encode(), 7, 5, (4, 9)).contains("pixel 3 holds 4 samples, the report 5")
        );
        let mut nan = a.clone();
        nan.film.aov[1][2] = f32::NAN;
        assert!(err(&nan.encode(), 7, 5, (4, 9)).contains("non-finite"));
    }
}
