//! The cluster's per-unit costs at a given size: one unit's accumulation
//! rendered for real (the Cornell box), then its encoding (size, time) and
//! its decoding and checks with each codec (the fastest of three runs), its
//! merge into the front end's f64 film (time), and the front end's
//! checkpoint of that film (size, time).
//!
//! cargo run --release --example accumulation_cost -- [WIDTH HEIGHT SPP]
//! Prints one JSON object; docs/benchmarks.md ("The cluster") uses it.

use caustic::cluster::accumulation::{Accumulation, CODEC, Codec};
use caustic::cluster::merge::MergedFilm;
use caustic::cluster::unit::RangeSet;
use caustic::gpu::{AdapterChoice, GpuContext};
use caustic::render::{RenderJob, RenderSettings};
use std::time::Instant;

fn main() -> anyhow::Result<()> {
    let args: Vec<u32> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("WIDTH HEIGHT SPP"))
        .collect();
    let (width, height, spp) = match args[..] {
        [w, h, s] => (w, h, s),
        _ => (1920, 1080, 1),
    };
    let adapter: AdapterChoice = std::env::var("CAUSTIC_ADAPTER")
        .unwrap_or_default()
        .parse()
        .unwrap();
    let ctx = GpuContext::new(&adapter)?;
    let scene = caustic::scene::load_scene_from_bytes(
        caustic::scene::DEFAULT_SCENE.as_bytes(),
        &caustic::scene::assets::Uploads::default(),
    )?
    .0;
    let settings = RenderSettings {
        width,
        height,
        spp,
        ..RenderSettings::for_scene(&scene)
    };
    let mut job = RenderJob::new(&ctx, &scene, settings)?;
    let t = Instant::now();
    let (film, _) = job.render_range(&ctx, (0, spp))?;
    let render_s = t.elapsed().as_secs_f64();
    let ranges = RangeSet::of((0, spp));
    let unit = Accumulation {
        ranges: ranges.clone(),
        film,
    };
    let fastest = |run: &mut dyn FnMut()| {
        (0..3)
            .map(|_| {
                let t = Instant::now();
                run();
                t.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min)
    };
    let mut codecs = Vec::new();
    for codec in [
        Codec::Deflate,
        Codec::Zstd(1),
        Codec::Ranges(1),
        Codec::Ranges(3),
    ] {
        let bytes = unit.encode_with(codec);
        let encode_s = fastest(&mut || drop(std::hint::black_box(unit.encode_with(codec))));
        let decode_s = fastest(&mut || {
            let decoded = Accumulation::decode(&bytes, width, height, &ranges);
            drop(std::hint::black_box(decoded.expect("decodes")));
        });
        codecs.push(serde_json::json!({
            "codec": format!("{codec:?}"), "in_use": codec == CODEC, "bytes": bytes.len(),
            "encode_s": encode_s, "decode_and_check_s": decode_s,
        }));
    }
    let decoded = Accumulation::decode(&unit.encode(), width, height, &ranges)?;
    let mut film = MergedFilm::new(width, height);
    // The first add also faults the new film's pages in; the second is the
    // steady cost of every later unit.
    let t = Instant::now();
    film.add(&decoded.film);
    let first_add_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    film.add(&decoded.film);
    let add_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let checkpoint = film.encode();
    let checkpoint_s = t.elapsed().as_secs_f64();
    let raw = width as u64 * height as u64 * 64;
    println!(
        "{}",
        serde_json::json!({
            "adapter": ctx.adapter_name(), "width": width, "height": height, "spp": spp,
            "render_s": render_s, "raw_bytes": raw, "codecs": codecs,
            "first_add_s": first_add_s, "add_s": add_s,
            "checkpoint_bytes": checkpoint.len(), "checkpoint_encode_s": checkpoint_s,
        })
    );
    Ok(())
}
