//! The job stream's messages from the server (`GET /api/v1/jobs/{id}/stream`):
//! the one definition stream.rs sends, the API document describes (its
//! `StreamEvent` and `TileHeader` schemas) and the tests decode. What a
//! viewer sends is view.rs's `ViewerMessage`.

use super::jobs::{JobState, WorkerRate};
use crate::render::{AdaptiveStats, IntegratorKind};
use crate::scene::CameraSpec;
use serde::{Deserialize, Serialize};

/// A text message: one JSON event.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum StreamEvent {
    /// Where the render stands, before each batch of tiles.
    Progress(Box<Progress>),
    /// The job's state changed (`error` says why it failed).
    State {
        job: String,
        state: JobState,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        error: Option<String>,
    },
    /// A denoised image of `spp` samples is ready (`?view=denoised` shows it).
    Checkpoint {
        job: String,
        spp: u32,
        denoiser: Option<String>,
    },
    /// Something the viewer asked cannot be done, or the job failed.
    Error { job: String, message: String },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Progress {
    pub job: String,
    pub state: JobState,
    pub spp_done: u32,
    pub spp_target: u32,
    /// The camera the image renders from (JobInfo.camera).
    pub camera: Option<CameraSpec>,
    /// Camera changes applied so far (tiles say which view they show).
    pub camera_moves: u32,
    pub elapsed_ms: u64,
    pub samples_per_second: f64,
    /// A cluster job's workers rendering it now.
    #[serde(default)]
    pub workers: Vec<WorkerRate>,
    pub integrator: Option<IntegratorKind>,
    pub denoiser: Option<String>,
    /// Under adaptive sampling (JobInfo.adaptive).
    #[schema(value_type = Option<Object>)]
    pub adaptive: Option<AdaptiveStats>,
    /// The image's estimated relMSE, while the frame has the film's planes.
    pub estimated_rel_mse: Option<f64>,
    /// Under adaptive sampling: which tiles still take samples.
    pub active_tiles: Option<ActiveTilesEvent>,
}

/// The adaptive tiles still sampled.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ActiveTilesEvent {
    /// Tile side in pixels.
    pub tile: u32,
    pub tiles_x: u32,
    pub tiles_y: u32,
    /// One bit per tile, row-major, least significant bit first, as
    /// lowercase hex (two digits a byte).
    pub bits: String,
}

/// A binary message is a u32 little-endian length N, N bytes of this
/// header as JSON, then the tile's PNG.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct TileHeader {
    pub job: String,
    pub x: u32,
    pub y: u32,
    pub w: u32,
    pub h: u32,
    /// Samples per pixel of the image the tile comes from.
    pub spp: u32,
    /// The tile's version: a viewer keeps the highest it has seen.
    pub seq: u64,
    pub denoised: bool,
    /// View messages accepted before this tile (tiles of an older look
    /// can be told apart).
    pub view: u64,
    /// Camera changes before the tile's image.
    pub camera: u32,
}

impl TileHeader {
    /// The tile message: the length-prefixed header, then `png`.
    pub fn message(&self, png: &[u8]) -> Vec<u8> {
        let header = serde_json::to_vec(self).expect("a header serializes");
        let mut out = Vec::with_capacity(4 + header.len() + png.len());
        out.extend_from_slice(&(header.len() as u32).to_le_bytes());
        out.extend_from_slice(&header);
        out.extend_from_slice(png);
        out
    }

    /// A tile message's header and PNG (for clients and tests).
    pub fn split(message: &[u8]) -> Result<(TileHeader, &[u8]), String> {
        let length = message
            .get(..4)
            .ok_or("a tile message shorter than its length")?;
        let n = u32::from_le_bytes(length.try_into().expect("four bytes")) as usize;
        let header = message
            .get(4..4 + n)
            .ok_or("a tile header longer than its message")?;
        let header = serde_json::from_slice(header).map_err(|e| format!("tile header: {e}"))?;
        Ok((header, &message[4 + n..]))
    }
}

impl StreamEvent {
    pub fn to_text(&self) -> String {
        serde_json::to_string(self).expect("an event serializes")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_carry_their_type_and_read_back() {
        let state = StreamEvent::State {
            job: "j".into(),
            state: JobState::Failed,
            error: Some("why".into()),
        };
        let text = state.to_text();
        assert_eq!(
            serde_json::from_str::<serde_json::Value>(&text).unwrap(),
            serde_json::json!({"type": "state", "job": "j", "state": "failed", "error": "why"})
        );
        assert_eq!(serde_json::from_str::<StreamEvent>(&text).unwrap(), state);
        let error = StreamEvent::Error {
            job: "j".into(),
            message: "m".into(),
        };
        assert!(error.to_text().starts_with(r#"{"type":"error""#));
    }

    #[test]
    fn a_tile_message_splits_into_its_header_and_png() {
        let header = TileHeader {
            job: "j".into(),
            x: 64,
            y: 0,
            w: 32,
            h: 64,
            spp: 4,
            seq: 9,
            denoised: false,
            view: 1,
            camera: 0,
        };
        let message = header.message(b"PNG");
        let (read, png) = TileHeader::split(&message).unwrap();
        assert_eq!((read, png), (header, &b"PNG"[..]));
        assert!(TileHeader::split(&message[..10]).is_err());
        assert!(TileHeader::split(&[1, 0]).is_err());
    }
}
