//! What the workers claim: the samples each holds in its film, renders or
//! is reporting, said every second (cluster::unit::Claim). A job counts
//! claimed units as taken, not waiting on the queue; the claims of a worker
//! that has gone quiet (killed, stopped, cut off) are handed to their jobs
//! to publish again at once, instead of after JetStream's ack wait.
//! Reports the front end holds but has not merged (their accumulations not
//! readable yet, as while a clustered store elects a leader) count as in
//! hand, so their samples are not published again meanwhile.

use super::Remote;
use crate::cluster::CLAIM_LIFETIME;
use crate::cluster::unit::{Claim, RangeSet};
use futures_util::StreamExt;
use std::collections::HashMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

struct Seen {
    at: Instant,
    jobs: HashMap<String, RangeSet>,
    samples_per_second: f64,
}

#[derive(Default)]
pub(super) struct Claims {
    workers: HashMap<String, Seen>,
    /// When any claim last arrived: while none arrive, this front end is
    /// the one cut off (or every worker is), and nobody is declared gone.
    last_any: Option<Instant>,
    /// By job, what workers that went quiet claimed.
    lost: HashMap<String, RangeSet>,
    /// By job and stream sequence, the reports being read.
    reported: HashMap<String, HashMap<u64, Reading>>,
}

/// A report being read: its samples, when it was first and last delivered.
struct Reading {
    ranges: RangeSet,
    first: Instant,
    last: Instant,
}

impl Reading {
    /// Still delivered: neither acknowledged elsewhere nor its job ended.
    fn seen_lately(&self) -> bool {
        self.last.elapsed() < REPORT_IN_HAND
    }
}

/// How long a report being read stays in hand without another delivery of
/// it (a report waiting for its object is delivered again every second or
/// so, or each time a read times out).
const REPORT_IN_HAND: Duration = Duration::from_secs(15);
/// How long a report whose object cannot be read holds its samples at all:
/// past it they count as late (the tail publishes them again), so that a
/// read failing for good does not hold the job for ever.
const REPORT_HOLD_LIMIT: Duration = Duration::from_secs(20);

impl Claims {
    fn note(&mut self, claim: Claim) {
        let now = Instant::now();
        self.last_any = Some(now);
        self.workers.insert(
            claim.worker,
            Seen {
                at: now,
                jobs: claim.jobs.into_iter().map(|j| (j.job, j.ranges)).collect(),
                samples_per_second: claim.samples_per_second,
            },
        );
    }

    /// Declares the workers unheard for CLAIM_LIFETIME gone (while others
    /// are heard); returns their names.
    fn sweep(&mut self) -> Vec<String> {
        // Reports of jobs that ended are never asked about again.
        self.reported.retain(|_, reports| {
            reports.retain(|_, r| r.seen_lately());
            !reports.is_empty()
        });
        let heard = self.last_any.is_some_and(|t| t.elapsed() < CLAIM_LIFETIME);
        if !heard {
            return Vec::new();
        }
        let gone: Vec<String> = self
            .workers
            .iter()
            .filter(|(_, s)| s.at.elapsed() >= CLAIM_LIFETIME)
            .map(|(w, _)| w.clone())
            .collect();
        for worker in &gone {
            let seen = self.workers.remove(worker).expect("listed above");
            for (job, ranges) in seen.jobs {
                self.lost.entry(job).or_default().extend(&ranges);
            }
        }
        gone
    }

    /// Samples of `job` that workers heard from claim.
    pub(super) fn claimed(&self, job: &str) -> RangeSet {
        let mut all = RangeSet::default();
        for seen in self.workers.values() {
            if let Some(ranges) = seen.jobs.get(job) {
                all.extend(ranges);
            }
        }
        all
    }

    /// A delivery of a report of `job` is being read.
    pub(super) fn note_report(&mut self, job: &str, sequence: u64, ranges: &RangeSet) {
        let now = Instant::now();
        self.reported
            .entry(job.to_owned())
            .or_default()
            .entry(sequence)
            .and_modify(|r| r.last = now)
            .or_insert(Reading {
                ranges: ranges.clone(),
                first: now,
                last: now,
            });
    }

    /// The report left the front end's hands (merged, dropped or refused).
    pub(super) fn report_done(&mut self, job: &str, sequence: u64) {
        if let Some(reports) = self.reported.get_mut(job) {
            reports.remove(&sequence);
            if reports.is_empty() {
                self.reported.remove(job);
            }
        }
    }

    /// Samples of `job` in the reports being read.
    pub(super) fn reported(&mut self, job: &str) -> RangeSet {
        let mut all = RangeSet::default();
        if let Some(reports) = self.reported.get_mut(job) {
            reports.retain(|_, r| r.seen_lately());
            for r in reports.values() {
                if r.first.elapsed() < REPORT_HOLD_LIMIT {
                    all.extend(&r.ranges);
                }
            }
        }
        all
    }

    /// Samples of `job` that workers claim or reports being read hold:
    /// none of them is late.
    pub(super) fn in_hand(&mut self, job: &str) -> RangeSet {
        let mut all = self.claimed(job);
        all.extend(&self.reported(job));
        all
    }

    /// Samples of `job` that gone workers claimed, once.
    pub(super) fn take_lost(&mut self, job: &str) -> Option<RangeSet> {
        self.lost.remove(job)
    }

    /// The workers rendering `job` now, with their pixel-samples per second.
    pub(super) fn workers_on(&self, job: &str) -> Vec<(String, f64)> {
        let mut on: Vec<(String, f64)> = self
            .workers
            .iter()
            .filter(|(_, s)| s.jobs.contains_key(job))
            .map(|(w, s)| (w.clone(), s.samples_per_second))
            .collect();
        on.sort_by(|a, b| a.0.cmp(&b.0));
        on
    }
}

impl Remote {
    /// Keeps the workers' claims until the process ends.
    pub(super) async fn route_claims(self: Arc<Self>) {
        loop {
            let mut claims = match self.cluster.claims().await {
                Ok(s) => s,
                Err(e) => {
                    tracing::warn!("subscribing to the workers' claims: {e:#}; retrying");
                    tokio::time::sleep(Duration::from_secs(1)).await;
                    continue;
                }
            };
            let mut sweep = tokio::time::interval(Duration::from_millis(500));
            loop {
                tokio::select! {
                    message = claims.next() => {
                        let Some(message) = message else { break };
                        match serde_json::from_slice::<Claim>(&message.payload) {
                            Ok(claim) => self.note_claim(claim),
                            Err(e) => tracing::warn!(subject = %message.subject, "a message that is not a claim: {e}"),
                        }
                    }
                    _ = sweep.tick() => {
                        let gone = self.claims.lock().unwrap().sweep();
                        for worker in gone {
                            tracing::warn!(worker, "a worker went quiet: what it claimed is published again");
                            self.metrics.workers.lock().unwrap().remove(&worker);
                        }
                    }
                }
            }
            tokio::time::sleep(Duration::from_secs(1)).await;
        }
    }

    fn note_claim(&self, claim: Claim) {
        if claim.samples_per_second > 0.0 {
            self.metrics
                .workers
                .lock()
                .unwrap()
                .insert(claim.worker.clone(), claim.samples_per_second);
        }
        self.claims.lock().unwrap().note(claim);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cluster::unit::JobClaim;

    fn claim(worker: &str, job: &str, ranges: &[(u32, u32)]) -> Claim {
        let mut set = RangeSet::default();
        for &r in ranges {
            set.insert(r);
        }
        Claim {
            worker: worker.into(),
            jobs: vec![JobClaim {
                job: job.into(),
                ranges: set,
            }],
            samples_per_second: 1.0,
        }
    }

    #[test]
    fn claims_unite_and_a_quiet_worker_hands_its_claims_back_once() {
        let mut claims = Claims::default();
        claims.note(claim("a", "j", &[(0, 4)]));
        claims.note(claim("b", "j", &[(4, 6), (8, 10)]));
        assert_eq!(claims.claimed("j").to_string(), "[0, 6) [8, 10)");
        assert_eq!(claims.workers_on("j").len(), 2);
        // Nobody quiet yet.
        assert!(claims.sweep().is_empty());
        claims.workers.get_mut("a").unwrap().at -= CLAIM_LIFETIME;
        assert_eq!(claims.sweep(), vec!["a".to_string()]);
        assert_eq!(claims.claimed("j").to_string(), "[4, 6) [8, 10)");
        assert_eq!(claims.take_lost("j").unwrap().to_string(), "[0, 4)");
        assert!(claims.take_lost("j").is_none());
        // With no claim heard from anyone for a while, the front end is the
        // one cut off: nobody is declared gone.
        claims.workers.get_mut("b").unwrap().at -= CLAIM_LIFETIME;
        claims.last_any = Some(Instant::now() - CLAIM_LIFETIME);
        assert!(claims.sweep().is_empty());
    }

    #[test]
    fn a_report_being_read_is_in_hand_until_done_or_unseen() {
        let mut claims = Claims::default();
        claims.note(claim("a", "j", &[(0, 2)]));
        claims.note_report("j", 7, &RangeSet::of((4, 6)));
        claims.note_report("j", 8, &RangeSet::of((8, 10)));
        assert_eq!(claims.in_hand("j").to_string(), "[0, 2) [4, 6) [8, 10)");
        assert_eq!(claims.claimed("j").to_string(), "[0, 2)");
        assert_eq!(claims.reported("j").to_string(), "[4, 6) [8, 10)");
        claims.report_done("j", 7);
        assert_eq!(claims.in_hand("j").to_string(), "[0, 2) [8, 10)");
        // A report no longer delivered (acknowledged elsewhere) lapses.
        claims
            .reported
            .get_mut("j")
            .unwrap()
            .get_mut(&8)
            .unwrap()
            .last -= REPORT_IN_HAND;
        assert_eq!(claims.in_hand("j").to_string(), "[0, 2)");
        assert!(claims.in_hand("other").is_empty());
        // One delivered again and again, its object never readable, holds
        // its samples only so long.
        claims.note_report("j", 9, &RangeSet::of((12, 14)));
        claims
            .reported
            .get_mut("j")
            .unwrap()
            .get_mut(&9)
            .unwrap()
            .first -= REPORT_HOLD_LIMIT;
        claims.note_report("j", 9, &RangeSet::of((12, 14)));
        assert!(claims.reported("j").is_empty());
        // The sweep forgets reports no longer delivered, of any job (one
        // that ended is never asked about again).
        claims.note_report("ended", 3, &RangeSet::of((0, 2)));
        claims
            .reported
            .get_mut("ended")
            .unwrap()
            .get_mut(&3)
            .unwrap()
            .last -= REPORT_IN_HAND;
        claims.sweep();
        assert!(!claims.reported.contains_key("ended"));
        assert!(claims.reported.contains_key("j"), "still delivered");
    }
}
