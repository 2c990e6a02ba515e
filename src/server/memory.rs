//! What the server's memory bounds add up to in the worst case: logged at
//! start-up, exported in /metrics, and checked against the process's
//! resident memory by tests/service/bounds.rs.

use super::ServeConfig;
use super::stream::{VIEWER_MESSAGE_BYTES, VIEWER_READ_BUFFER_BYTES};

/// Every bounded pool of memory, in bytes.
#[derive(Clone, Copy, Debug)]
pub struct MemoryPlan {
    /// Request bodies being read (`max_parsing` uploads of `max_upload_bytes`).
    pub bodies: u64,
    /// Scenes being parsed and laid out (`max_parse_bytes`), with their
    /// decoded textures (twice the texel budget each: decoding and packing).
    pub parsing: u64,
    /// Viewers' unread messages and read buffers.
    pub viewers: u64,
    /// Waiting jobs' prepared scenes.
    pub queued: u64,
    /// Finished images decoded for viewers and downloads.
    pub results: u64,
}

impl MemoryPlan {
    pub fn of(config: &ServeConfig) -> Self {
        MemoryPlan {
            bodies: config.upload_memory_bytes() as u64,
            parsing: config.max_parse_bytes
                + config.max_parsing.max(1) as u64 * 2 * config.limits.max_texture_bytes,
            viewers: config.max_viewers as u64
                * (VIEWER_MESSAGE_BYTES + VIEWER_READ_BUFFER_BYTES) as u64,
            queued: config.max_queued_bytes,
            results: config.result_cache_bytes as u64,
        }
    }

    pub fn total(&self) -> u64 {
        self.bodies + self.parsing + self.viewers + self.queued + self.results
    }
}

/// Logs what the memory bounds add up to in the worst case, and warns when
/// that exceeds three quarters of the machine's memory.
pub fn check_memory_plan(config: &ServeConfig) {
    let plan = MemoryPlan::of(config);
    let total = std::fs::read_to_string("/proc/meminfo").ok().and_then(|m| {
        m.lines()
            .find_map(|l| l.strip_prefix("MemTotal:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
            .map(|kib| kib << 10)
    });
    tracing::info!(
        bodies_mib = plan.bodies >> 20,
        parsing_mib = plan.parsing >> 20,
        viewers_mib = plan.viewers >> 20,
        queued_mib = plan.queued >> 20,
        result_cache_mib = plan.results >> 20,
        machine_mib = total.map(|t| t >> 20),
        "memory bounds (running jobs come on top, bounded by the texel and triangle limits)"
    );
    if let Some(total) = total
        && plan.total() > total / 4 * 3
    {
        tracing::warn!(
            worst_mib = plan.total() >> 20,
            machine_mib = total >> 20,
            "the memory bounds add up to more than 3/4 of this machine's memory: lower --max-parsing, --max-upload-mb, --max-parse-mb, --max-texture-mb or --max-queued-mb"
        );
    }
}
