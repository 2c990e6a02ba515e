//! What a worker holds: per job, the ranges its GPU film holds and the
//! units they answer, the ranges it renders now, and the films on their way
//! to the store. The worker says it every second (its claim), and keeps
//! the units it holds from being delivered to another worker (JetStream's
//! progress acknowledgements) until their film is reported.

use crate::cluster::unit::{Claim, JobClaim, RangeSet};
use async_nats::jetstream::Message;
use std::collections::BTreeMap;
use std::time::Instant;

/// One job's film on this worker's GPU.
pub struct Film {
    pub width: u32,
    pub height: u32,
    /// Samples in the film.
    pub ranges: RangeSet,
    /// Samples being rendered into it now.
    pub rendering: RangeSet,
    /// The units the film answers (acknowledged once it is reported).
    pub messages: Vec<Message>,
    /// When its first range was rendered.
    pub since: Instant,
    /// Rendering time in the film.
    pub seconds: f64,
    /// The front end asked for it (a viewer, a checkpoint, the job's end).
    pub report_asked: bool,
}

impl Film {
    pub fn new(width: u32, height: u32) -> Film {
        Film {
            width,
            height,
            ranges: RangeSet::default(),
            rendering: RangeSet::default(),
            messages: Vec::new(),
            since: Instant::now(),
            seconds: 0.0,
            report_asked: false,
        }
    }

    /// Samples in the film or being rendered into it.
    pub fn claimed(&self) -> RangeSet {
        let mut all = self.ranges.clone();
        all.extend(&self.rendering);
        all
    }

    /// Deliveries of its units beyond their first.
    pub fn redelivered(&self) -> u32 {
        self.messages
            .iter()
            .filter_map(|m| m.info().ok().map(|i| (i.delivered - 1).max(0) as u32))
            .sum()
    }
}

/// A film taken from the GPU, until its report is in the stream.
struct Sent {
    job: String,
    ranges: RangeSet,
    messages: Vec<Message>,
}

#[derive(Default)]
pub struct Holdings {
    pub films: BTreeMap<String, Film>,
    sent: BTreeMap<u64, Sent>,
    next: u64,
}

impl Holdings {
    /// What the worker claims now.
    pub fn claim(&self, worker: &str, samples_per_second: f64) -> Claim {
        let mut jobs: BTreeMap<&str, RangeSet> = BTreeMap::new();
        for (job, film) in &self.films {
            jobs.entry(job).or_default().extend(&film.claimed());
        }
        for sent in self.sent.values() {
            jobs.entry(&sent.job).or_default().extend(&sent.ranges);
        }
        Claim {
            worker: worker.to_owned(),
            jobs: jobs
                .into_iter()
                .map(|(job, ranges)| JobClaim {
                    job: job.to_owned(),
                    ranges,
                })
                .collect(),
            samples_per_second,
        }
    }

    /// Every unit held, to keep from redelivery.
    pub fn messages(&self) -> Vec<Message> {
        let films = self.films.values().flat_map(|f| f.messages.iter());
        let sent = self.sent.values().flat_map(|s| s.messages.iter());
        films.chain(sent).cloned().collect()
    }

    /// The job's film leaves the GPU: its units stay claimed (and kept
    /// from redelivery) until `landed` with the returned id.
    pub fn send(&mut self, job: &str) -> Option<(u64, Film)> {
        let film = self.films.remove(job)?;
        self.next += 1;
        self.sent.insert(
            self.next,
            Sent {
                job: job.to_owned(),
                ranges: film.ranges.clone(),
                messages: film.messages.clone(),
            },
        );
        Some((self.next, film))
    }

    /// The report of a sent film is in the stream, or its units went back.
    pub fn landed(&mut self, id: u64) {
        self.sent.remove(&id);
    }

    /// The jobs whose films are due: asked for, or holding `seconds` of
    /// rendering.
    pub fn due(&self, seconds: f64) -> Vec<String> {
        self.films
            .iter()
            .filter(|(_, f)| {
                !f.ranges.is_empty()
                    && (f.report_asked || f.since.elapsed().as_secs_f64() >= seconds)
            })
            .map(|(job, _)| job.clone())
            .collect()
    }

    /// The job whose film was started first, other than `except`.
    pub fn oldest_other(&self, except: &str) -> Option<String> {
        self.films
            .iter()
            .filter(|(job, f)| job.as_str() != except && !f.ranges.is_empty())
            .min_by_key(|(_, f)| f.since)
            .map(|(job, _)| job.clone())
    }
}
