//! What one viewer chooses to see of a job's image: the look of its tiles
//! (exposure, tonemap, channel) and raw or denoised. Chosen with the
//! WebSocket's `{"type":"view", ...}` message; the server then sends every
//! tile in that look.

use super::frame::{Frame, FramePlanes};
use crate::output::{Tonemap, linear_to_srgb};
use serde::Deserialize;

/// Which of the film's planes a tile shows.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Channel {
    #[default]
    Color,
    Albedo,
    /// World-space normal, (n + 1) / 2.
    Normal,
    /// Distance to the first hit over the frame's largest.
    Depth,
    /// The standard error of each pixel's mean (the square root of the
    /// variance of the mean), in radiance.
    Variance,
}

/// How values become display colours.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ViewTonemap {
    /// The view transforms of `output::Tonemap` (PBR Neutral the default).
    #[default]
    Neutral,
    Aces,
    Agx,
    Clamp,
    /// False colour of each pixel's estimated relative error (variance of
    /// the mean over mean² + 0.01 per channel, the bench's relMSE measure),
    /// log10 from -5 (dark) to 0 (yellow); the channel is ignored.
    Error,
}

/// The look of a tile: every tile of one look is encoded once per frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Look {
    /// Exposure in stops, as f32 bits (so that looks hash).
    exposure_bits: u32,
    pub tonemap: ViewTonemap,
    pub channel: Channel,
}

/// The most stops a viewer may push the exposure either way.
pub const MAX_EXPOSURE: f32 = 20.0;

/// A viewer's choice, from its `view` message.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ViewChoice {
    pub look: Look,
    pub denoised: bool,
    /// Keep the film's planes published whatever the look, for the
    /// progress events' error estimate (a viewer's convergence chart).
    pub statistics: bool,
    /// Flow control: at most this many tile bytes sent and not yet
    /// acknowledged (`{"type":"ack","bytes"}`, the tile bytes received);
    /// 0 sends as fast as the connection takes them.
    pub window: u64,
}

/// The flow-control window's bounds (`window`), in bytes.
pub const WINDOW_BYTES: std::ops::RangeInclusive<u64> = (64 << 10)..=(64 << 20);

/// What a viewer sends.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ViewerMessage {
    View(ViewChoice),
    /// Tile bytes (binary payloads) received so far.
    Ack(u64),
}

impl ViewerMessage {
    pub fn parse(text: &str) -> Result<ViewerMessage, String> {
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|e| format!("not JSON: {e}"))?;
        if value.get("type").and_then(|t| t.as_str()) == Some("ack") {
            #[derive(Deserialize)]
            #[serde(deny_unknown_fields)]
            struct Ack {
                #[serde(rename = "type")]
                _type: String,
                bytes: u64,
            }
            let ack: Ack =
                serde_json::from_value(value).map_err(|e| format!("ack message: {e}"))?;
            return Ok(ViewerMessage::Ack(ack.bytes));
        }
        ViewChoice::parse(text).map(ViewerMessage::View)
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ViewMessage {
    #[serde(rename = "type")]
    _type: String,
    #[serde(default)]
    exposure: f32,
    #[serde(default)]
    tonemap: ViewTonemap,
    #[serde(default)]
    channel: Channel,
    #[serde(default)]
    denoised: bool,
    #[serde(default)]
    statistics: bool,
    #[serde(default)]
    window: u64,
}

impl ViewChoice {
    /// Parses a viewer's text message; the error says what was wrong with
    /// it (an unknown key, type or value, or an exposure out of range).
    pub fn parse(text: &str) -> Result<ViewChoice, String> {
        let kind: serde_json::Value =
            serde_json::from_str(text).map_err(|e| format!("not JSON: {e}"))?;
        match kind.get("type").and_then(|t| t.as_str()) {
            Some("view") => {}
            Some(other) => {
                return Err(format!(
                    "unknown message type {other:?} (viewers send \"view\" and \"ack\")"
                ));
            }
            None => return Err("a message needs \"type\": \"view\"".into()),
        }
        let m: ViewMessage =
            serde_json::from_value(kind).map_err(|e| format!("view message: {e}"))?;
        if !m.exposure.is_finite() || m.exposure.abs() > MAX_EXPOSURE {
            return Err(format!(
                "view message: exposure {} is outside [-{MAX_EXPOSURE}, {MAX_EXPOSURE}] stops",
                m.exposure
            ));
        }
        if m.window != 0 && !WINDOW_BYTES.contains(&m.window) {
            return Err(format!(
                "view message: window {} is outside {}..={} bytes (0: no flow control)",
                m.window,
                WINDOW_BYTES.start(),
                WINDOW_BYTES.end()
            ));
        }
        Ok(ViewChoice {
            look: Look::new(m.exposure, m.tonemap, m.channel),
            denoised: m.denoised,
            statistics: m.statistics,
            window: m.window,
        })
    }

    /// Whether this viewer wants the worker to publish the film's planes.
    pub fn needs_planes(&self) -> bool {
        self.statistics || self.look.needs_planes()
    }
}

impl ViewChoice {
    /// The choice of a stream's URL: `view` (raw or denoised), `exposure`,
    /// `tonemap`, `channel`, `statistics`, `window`; the error names the
    /// parameter.
    pub fn from_query(
        query: &std::collections::HashMap<String, String>,
    ) -> Result<ViewChoice, (&'static str, String)> {
        let mut message = serde_json::json!({ "type": "view" });
        match query.get("view").map(String::as_str) {
            None | Some("raw") => {}
            Some("denoised") => message["denoised"] = true.into(),
            Some(other) => {
                return Err((
                    "view",
                    format!("view must be raw or denoised, not `{other}`"),
                ));
            }
        }
        for key in ["exposure", "tonemap", "channel", "statistics", "window"] {
            let Some(v) = query.get(key) else { continue };
            let bad = |what: &str| (key, format!("{key} must be {what}, not `{v}`"));
            message[key] = match key {
                "exposure" => v
                    .parse::<f32>()
                    .map_err(|_| bad("a number of stops"))?
                    .into(),
                "statistics" => v.parse::<bool>().map_err(|_| bad("true or false"))?.into(),
                "window" => v
                    .parse::<u64>()
                    .map_err(|_| bad("a number of bytes"))?
                    .into(),
                _ => v.as_str().into(),
            };
            // Checked one key at a time, so that the error names its key.
            let alone = serde_json::json!({ "type": "view", key: message[key] });
            ViewChoice::parse(&alone.to_string()).map_err(|e| (key, e))?;
        }
        ViewChoice::parse(&message.to_string()).map_err(|e| ("view", e))
    }
}

impl Look {
    pub fn new(exposure: f32, tonemap: ViewTonemap, channel: Channel) -> Self {
        Look {
            // -0 and 0 are one look.
            exposure_bits: (exposure + 0.0).to_bits(),
            tonemap,
            channel,
        }
    }

    pub fn exposure(&self) -> f32 {
        f32::from_bits(self.exposure_bits)
    }

    /// Whether tiles of this look read the planes beside the estimate.
    pub fn needs_planes(&self) -> bool {
        self.channel != Channel::Color || self.tonemap == ViewTonemap::Error
    }

    /// The sRGB pixels of `rect` in this look (planes present if needed).
    pub fn tile(&self, frame: &Frame, (x, y, w, h): (u32, u32, u32, u32)) -> image::RgbImage {
        let mut out = image::RgbImage::new(w, h);
        for row in 0..h {
            for col in 0..w {
                let i = ((y + row) * frame.image.width + x + col) as usize;
                out.put_pixel(col, row, image::Rgb(self.pixel(frame, i)));
            }
        }
        out
    }

    fn pixel(&self, frame: &Frame, i: usize) -> [u8; 3] {
        let planes = frame.planes.as_ref();
        let plane = || planes.expect("a look that needs planes has them");
        if self.tonemap == ViewTonemap::Error {
            return false_colour(relative_error(frame.image.pixels[i], plane().variance[i]));
        }
        let value = match self.channel {
            Channel::Color => frame.image.pixels[i],
            Channel::Albedo => plane().albedo[i],
            Channel::Variance => plane().variance[i].map(|v| v.max(0.0).sqrt()),
            Channel::Normal => return plane().normal[i].map(|n| unit_to_byte(0.5 * n + 0.5)),
            Channel::Depth => {
                let p: &FramePlanes = plane();
                let d = unit_to_byte(p.depth[i] / p.max_depth.max(f32::MIN_POSITIVE));
                return [d; 3];
            }
        };
        let scale = self.exposure().exp2();
        let curve = match self.tonemap {
            ViewTonemap::Clamp => Tonemap::Clamp,
            ViewTonemap::Aces => Tonemap::Aces,
            ViewTonemap::Agx => Tonemap::Agx,
            ViewTonemap::Neutral | ViewTonemap::Error => Tonemap::Neutral,
        };
        curve
            .apply(value.map(|v| v * scale))
            .map(|v| unit_to_byte(linear_to_srgb(v)))
    }
}

fn unit_to_byte(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8
}

/// A pixel's estimated relMSE, as src/metrics.rs's `rel_mse` measures it
/// against a reference: per channel the variance of the mean over the
/// mean squared plus 0.01, averaged over the channels.
pub fn relative_error(mean: [f32; 3], variance_of_mean: [f32; 3]) -> f32 {
    (0..3)
        .map(|c| variance_of_mean[c].max(0.0) / (mean[c] * mean[c] + 0.01))
        .sum::<f32>()
        / 3.0
}

/// The image's estimated relMSE: `relative_error` averaged over the pixels.
pub fn image_relative_error(mean: &[[f32; 3]], variance_of_mean: &[[f32; 3]]) -> f64 {
    mean.iter()
        .zip(variance_of_mean)
        .map(|(m, v)| relative_error(*m, *v) as f64)
        .sum::<f64>()
        / mean.len().max(1) as f64
}

/// log10(error) over [-5, 0] along a dark-blue to yellow ramp.
fn false_colour(error: f32) -> [u8; 3] {
    const RAMP: [[f32; 3]; 5] = [
        [68.0, 1.0, 84.0],
        [59.0, 82.0, 139.0],
        [33.0, 145.0, 140.0],
        [94.0, 201.0, 98.0],
        [253.0, 231.0, 37.0],
    ];
    let t = ((error.max(1e-12).log10() + 5.0) / 5.0).clamp(0.0, 1.0) * 4.0;
    let k = (t.floor() as usize).min(3);
    let f = t - k as f32;
    std::array::from_fn(|c| (RAMP[k][c] + (RAMP[k + 1][c] - RAMP[k][c]) * f + 0.5) as u8)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::Image;

    fn frame_with_planes(value: f32, variance: f32) -> Frame {
        let image = Image::new(2, 1, vec![[value; 3]; 2]);
        Frame::new(image, 4, 64, vec![1]).with_planes(FramePlanes {
            variance: vec![[variance; 3]; 2],
            albedo: vec![[0.5, 0.25, 1.0]; 2],
            normal: vec![[0.0, 0.0, -1.0]; 2],
            depth: vec![1.0, 2.0],
            samples: vec![4; 2],
            max_depth: 2.0,
            estimated_rel_mse: 0.0,
        })
    }

    #[test]
    fn view_messages_are_checked_key_by_key() {
        let v = ViewChoice::parse(r#"{"type":"view","exposure":1.5,"tonemap":"clamp","channel":"albedo","denoised":true}"#).unwrap();
        assert_eq!(v.look, Look::new(1.5, ViewTonemap::Clamp, Channel::Albedo));
        assert!(v.denoised && !v.statistics && v.needs_planes());
        let v = ViewChoice::parse(r#"{"type":"view","statistics":true}"#).unwrap();
        assert!(v.needs_planes() && !v.look.needs_planes());
        assert_eq!(
            ViewChoice::parse(r#"{"type":"view"}"#).unwrap(),
            ViewChoice::default()
        );
        for (bad, says) in [
            (r#"{"type":"view","gamma":2}"#, "unknown field `gamma`"),
            (r#"{"type":"view","tonemap":"reinhard"}"#, "reinhard"),
            (r#"{"type":"view","channel":"alpha"}"#, "alpha"),
            (r#"{"type":"view","exposure":40}"#, "outside"),
            (r#"{"type":"zoom"}"#, "unknown message type"),
            (r#"{"type":"view","window":10}"#, "window"),
            (r#"{"exposure":1}"#, "\"type\""),
            ("view", "not JSON"),
        ] {
            let e = ViewChoice::parse(bad).unwrap_err();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn the_url_and_acks_parse_like_messages() {
        let q = |pairs: &[(&str, &str)]| {
            pairs
                .iter()
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect::<std::collections::HashMap<_, _>>()
        };
        let v = ViewChoice::from_query(&q(&[
            ("statistics", "true"),
            ("window", "262144"),
            ("exposure", "-1"),
            ("token", "ignored"),
        ]))
        .unwrap();
        assert!(v.statistics && v.window == 262144 && v.look.exposure() == -1.0);
        for (key, value) in [("statistics", "yes"), ("window", "12"), ("window", "-1")] {
            let (field, e) = ViewChoice::from_query(&q(&[(key, value)])).unwrap_err();
            assert_eq!(field, key, "{e}");
        }
        assert_eq!(
            ViewerMessage::parse(r#"{"type":"ack","bytes":12345}"#),
            Ok(ViewerMessage::Ack(12345))
        );
        assert!(
            ViewerMessage::parse(r#"{"type":"ack"}"#)
                .unwrap_err()
                .contains("bytes")
        );
    }

    #[test]
    fn exposure_scales_the_linear_value_before_the_curve() {
        let frame = frame_with_planes(0.1, 0.0);
        let byte = |stops: f32| {
            Look::new(stops, ViewTonemap::Clamp, Channel::Color).tile(&frame, (0, 0, 1, 1))[(0, 0)]
                .0[0]
        };
        let expect = |v: f32| unit_to_byte(linear_to_srgb(v));
        assert_eq!(byte(0.0), expect(0.1));
        assert_eq!(byte(1.0), expect(0.2));
        assert_eq!(byte(-2.0), expect(0.025));
        assert_eq!(byte(4.0), 255, "clamped above 1");
    }

    #[test]
    fn channels_read_their_planes() {
        let frame = frame_with_planes(0.3, 0.04);
        let px = |channel, x| {
            Look::new(0.0, ViewTonemap::Clamp, channel).tile(&frame, (0, 0, 2, 1))[(x, 0)].0
        };
        let srgb = |v: f32| unit_to_byte(linear_to_srgb(v));
        assert_eq!(px(Channel::Albedo, 0), [srgb(0.5), srgb(0.25), srgb(1.0)]);
        assert_eq!(px(Channel::Normal, 0), [128, 128, 0]);
        assert_eq!(px(Channel::Depth, 0), [128; 3]);
        assert_eq!(px(Channel::Depth, 1), [255; 3]);
        assert_eq!(px(Channel::Variance, 0), [srgb(0.2); 3]);
    }

    #[test]
    fn the_error_view_orders_pixels_by_their_relative_error() {
        assert_eq!(false_colour(1e-5), [68, 1, 84]);
        assert_eq!(false_colour(1.0), [253, 231, 37]);
        assert_eq!(false_colour(1e3), [253, 231, 37]);
        let e = relative_error([0.5; 3], [0.01; 3]);
        assert!((e - 0.01 / 0.26).abs() < 1e-6, "{e}");
        let noisy = Look::new(0.0, ViewTonemap::Error, Channel::Color)
            .tile(&frame_with_planes(0.5, 0.01), (0, 0, 1, 1))[(0, 0)]
            .0;
        let clean = Look::new(0.0, ViewTonemap::Error, Channel::Color)
            .tile(&frame_with_planes(0.5, 1e-6), (0, 0, 1, 1))[(0, 0)]
            .0;
        // Along the ramp green rises throughout.
        assert!(noisy[1] > clean[1], "{noisy:?} {clean:?}");
    }

    #[test]
    fn looks_needing_planes_are_not_encoded_without_them() {
        let frame = Frame::new(Image::new(1, 1, vec![[1.0; 3]]), 1, 64, vec![1]);
        let albedo = Look::new(0.0, ViewTonemap::Neutral, Channel::Albedo);
        assert!(frame.tile_png_in(0, &albedo).is_none());
        assert!(frame.tile_png_in(0, &Look::default()).is_some());
        // Many looks: every one still encodes, past the cached ones too.
        for stops in 0..20 {
            let look = Look::new(stops as f32 * 0.5, ViewTonemap::Neutral, Channel::Color);
            assert!(frame.tile_png_in(0, &look).is_some());
        }
    }
}
