//! The messages of the cluster: a work unit (a job's scene, settings and a
//! range of samples), a worker's report of the ranges its film holds, its
//! claim on what it holds and renders (said every second), the job's record
//! in the key-value bucket, and the set of sample ranges a job has merged.

use crate::server::JobSettings;
use serde::{Deserialize, Serialize};

/// Samples [s0, s1) of every pixel of a job: what one message on the work
/// queue asks a worker to render.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Unit {
    pub job: String,
    /// The scene bundle's object in the store (cluster::bundle).
    pub digest: String,
    pub settings: JobSettings,
    pub samples: (u32, u32),
}

impl Unit {
    /// Parses a message; anything else is refused with the reason.
    pub fn parse(payload: &[u8]) -> anyhow::Result<Unit> {
        let unit: Unit =
            serde_json::from_slice(payload).map_err(|e| anyhow::anyhow!("not a work unit: {e}"))?;
        anyhow::ensure!(
            unit.samples.0 < unit.samples.1,
            "the unit's sample range [{}, {}) is empty",
            unit.samples.0,
            unit.samples.1
        );
        anyhow::ensure!(
            crate::cluster::valid_token(&unit.job),
            "the unit's job id `{}` is not a job id",
            unit.job
        );
        Ok(unit)
    }

    /// The deduplication id of its message (JetStream's Nats-Msg-Id).
    pub fn message_id(&self, attempt: u32) -> String {
        format!("{}.{}.{}", self.job, self.samples.0, attempt)
    }
}

/// A worker's answer: the accumulation of every range its film of the job
/// held, or why units cannot be rendered anywhere.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Report {
    pub job: String,
    pub worker: String,
    /// The sample ranges reported (older workers sent one as `samples`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ranges: Option<RangeSet>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub samples: Option<(u32, u32)>,
    /// Where the accumulation is in the object store; None with `error`.
    pub object: Option<String>,
    /// Why the units cannot be rendered anywhere (the job fails with it).
    pub error: Option<String>,
    /// Wall time of the renders, and pixel-samples per second they reached.
    pub seconds: f64,
    pub samples_per_second: f64,
    /// Deliveries of the units beyond their first (redeliveries).
    pub redelivered: u32,
}

impl Report {
    /// The ranges the report covers, in either form; empty names none.
    pub fn ranges(&self) -> RangeSet {
        match (&self.ranges, self.samples) {
            (Some(r), _) => r.clone(),
            (None, Some(s)) => RangeSet::of(s),
            (None, None) => RangeSet::default(),
        }
    }
}

/// What a worker holds and renders, said every second on core NATS
/// (`caustic.claims.<worker>`), an empty one while it idles: the front end
/// keeps claimed units off its count of units waiting on the queue, and
/// publishes again what a worker that has gone quiet claimed, so neither a
/// report held back nor a lost worker holds a job up. A lost claim only
/// delays; it never loses work.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Claim {
    pub worker: String,
    pub jobs: Vec<JobClaim>,
    /// The worker's measured pixel-samples per second.
    pub samples_per_second: f64,
}

/// The samples of one job a worker's film holds, renders now or is
/// reporting.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobClaim {
    pub job: String,
    pub ranges: RangeSet,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RecordState {
    Running,
    Cancelled,
    Finished,
    Failed,
}

/// A job as the cluster knows it (the key-value bucket): what its units
/// are, and which samples the front end's last checkpoint holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobRecord {
    pub job: String,
    pub digest: String,
    pub settings: JobSettings,
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    /// Samples per unit (the last unit may hold fewer).
    pub unit_spp: u32,
    pub state: RecordState,
    /// The sample ranges in the checkpoint object `film/<job>/<generation>`.
    pub checkpoint: RangeSet,
    /// Commits so far (0: none, no checkpoint object).
    pub generation: u64,
}

impl JobRecord {
    /// The job's units, in sample order.
    pub fn units(&self) -> impl Iterator<Item = (u32, u32)> + '_ {
        (0..self.spp)
            .step_by(self.unit_spp as usize)
            .map(|s| (s, (s + self.unit_spp).min(self.spp)))
    }
}

/// Disjoint sample ranges, sorted.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RangeSet(Vec<(u32, u32)>);

impl RangeSet {
    /// The set of one range ([a, a) is the empty set).
    pub fn of((a, b): (u32, u32)) -> RangeSet {
        let mut set = RangeSet::default();
        set.insert((a, b));
        set
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    pub fn iter(&self) -> impl Iterator<Item = (u32, u32)> + '_ {
        self.0.iter().copied()
    }

    /// Whether any range of `other` overlaps this set.
    pub fn overlaps_any(&self, other: &RangeSet) -> bool {
        other.iter().any(|r| self.overlaps(r))
    }

    /// Adds every range of `other` that does not overlap the set.
    pub fn extend(&mut self, other: &RangeSet) {
        for r in other.iter() {
            for part in self.missing(r) {
                self.insert(part);
            }
        }
    }

    pub fn total(&self) -> u32 {
        self.0.iter().map(|(a, b)| b - a).sum()
    }

    pub fn overlaps(&self, (a, b): (u32, u32)) -> bool {
        self.0.iter().any(|&(x, y)| a < y && x < b)
    }

    /// Whether all of [a, b) is in the set.
    pub fn covers(&self, (a, b): (u32, u32)) -> bool {
        self.0.iter().any(|&(x, y)| x <= a && b <= y)
    }

    /// Adds [a, b), which must not overlap the set (false and no change if it does).
    pub fn insert(&mut self, (a, b): (u32, u32)) -> bool {
        if a >= b || self.overlaps((a, b)) {
            return false;
        }
        let i = self.0.partition_point(|&(x, _)| x < a);
        self.0.insert(i, (a, b));
        // Touching ranges become one.
        let mut merged: Vec<(u32, u32)> = Vec::with_capacity(self.0.len());
        for &(x, y) in &self.0 {
            match merged.last_mut() {
                Some(last) if last.1 == x => last.1 = y,
                _ => merged.push((x, y)),
            }
        }
        self.0 = merged;
        true
    }

    /// The parts of [a, b) not in the set.
    pub fn missing(&self, (a, b): (u32, u32)) -> Vec<(u32, u32)> {
        let mut out = Vec::new();
        let mut at = a;
        for &(x, y) in &self.0 {
            if y <= at || x >= b {
                continue;
            }
            if x > at {
                out.push((at, x));
            }
            at = at.max(y);
        }
        if at < b {
            out.push((at, b));
        }
        out
    }

    /// The set less every range of `other`.
    pub fn without(&self, other: &RangeSet) -> RangeSet {
        let mut out = RangeSet::default();
        for r in self.iter() {
            for part in other.missing(r) {
                out.insert(part);
            }
        }
        out
    }

    /// Whether the set is exactly [0, end) for some end (true when empty).
    pub fn is_prefix(&self) -> bool {
        matches!(self.0.as_slice(), [] | [(0, _)])
    }
}

impl std::fmt::Display for RangeSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.0.is_empty() {
            return write!(f, "(none)");
        }
        for (i, (a, b)) in self.0.iter().enumerate() {
            write!(f, "{}[{a}, {b})", if i > 0 { " " } else { "" })?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_sets_merge_refuse_overlaps_and_list_gaps() {
        let mut s = RangeSet::default();
        assert!(s.insert((4, 8)));
        assert!(s.insert((0, 2)));
        assert!(!s.insert((7, 9)), "overlaps [4, 8)");
        assert!(!s.insert((3, 3)), "empty");
        assert!(s.insert((2, 4)));
        assert_eq!(s, RangeSet(vec![(0, 8)]));
        assert!(s.insert((10, 12)));
        assert_eq!(s.total(), 10);
        assert!(s.covers((1, 8)) && !s.covers((7, 11)));
        assert_eq!(s.missing((0, 14)), vec![(8, 10), (12, 14)]);
        assert_eq!(s.missing((9, 11)), vec![(9, 10)]);
        assert!(s.missing((0, 8)).is_empty());
    }

    #[test]
    fn a_set_less_another_and_prefixes() {
        let mut s = RangeSet::of((0, 10));
        s.insert((12, 20));
        let mut cut = RangeSet::of((2, 4));
        cut.insert((9, 14));
        let left = s.without(&cut);
        assert_eq!(left.iter().collect::<Vec<_>>(), [(0, 2), (4, 9), (14, 20)]);
        assert_eq!(left.total(), 13);
        assert!(RangeSet::default().is_prefix());
        assert!(RangeSet::of((0, 5)).is_prefix());
        assert!(!RangeSet::of((1, 5)).is_prefix());
        assert!(!s.is_prefix(), "a gap at [10, 12)");
        s.insert((10, 12));
        assert!(s.is_prefix());
    }

    #[test]
    fn units_cover_the_job_once() {
        let record = JobRecord {
            job: "j".into(),
            digest: "d".into(),
            settings: JobSettings::default(),
            width: 1,
            height: 1,
            spp: 10,
            unit_spp: 4,
            state: RecordState::Running,
            checkpoint: RangeSet::default(),
            generation: 0,
        };
        let units: Vec<_> = record.units().collect();
        assert_eq!(units, vec![(0, 4), (4, 8), (8, 10)]);
    }

    #[test]
    fn messages_that_are_not_units_are_refused() {
        let ok = br#"{"job":"abc","digest":"d","settings":{},"samples":[0,4]}"#;
        assert_eq!(Unit::parse(ok).unwrap().samples, (0, 4));
        for (bad, why) in [
            (&b"hello"[..], "not a work unit"),
            (
                br#"{"job":"abc","digest":"d","settings":{},"samples":[4,4]}"#,
                "empty",
            ),
            (
                br#"{"job":"a.b","digest":"d","settings":{},"samples":[0,4]}"#,
                "not a job id",
            ),
            (
                br#"{"job":"abc","digest":"d","settings":{"spp":"x"},"samples":[0,4]}"#,
                "not a work unit",
            ),
            (
                br#"{"job":"abc","digest":"d","settings":{},"samples":[0,4],"x":1}"#,
                "not a work unit",
            ),
        ] {
            let e = Unit::parse(bad).unwrap_err().to_string();
            assert!(e.contains(why), "{e}");
        }
    }
}
