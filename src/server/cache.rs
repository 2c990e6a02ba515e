//! Finished images decoded from disk, kept for the viewers and downloads
//! that follow (a job's viewers share one decode), within a byte budget:
//! the least recently used go first.

use super::jobs::Frame;
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

pub struct ResultCache {
    capacity: usize,
    /// Most recently used last.
    entries: Mutex<VecDeque<(String, bool, Arc<Frame>)>>,
}

fn frame_bytes(f: &Frame) -> usize {
    f.bytes()
}

impl ResultCache {
    pub fn new(capacity: usize) -> Self {
        ResultCache {
            capacity,
            entries: Mutex::new(VecDeque::new()),
        }
    }

    /// The cached frame of job `id` (raw or `denoised`), or the one `load`
    /// makes (None: nothing to cache).
    pub fn get_or_load(
        &self,
        id: &str,
        denoised: bool,
        load: impl FnOnce() -> Option<Arc<Frame>>,
    ) -> Option<Arc<Frame>> {
        {
            let mut entries = self.entries.lock().unwrap();
            if let Some(i) = entries
                .iter()
                .position(|(k, d, _)| k == id && *d == denoised)
            {
                let entry = entries.remove(i).expect("found");
                let frame = entry.2.clone();
                entries.push_back(entry);
                return Some(frame);
            }
        }
        // Decoded without the lock: a second viewer may decode it too.
        let frame = load()?;
        self.insert(id, denoised, frame.clone());
        Some(frame)
    }

    /// Keeps `frame` as job `id`'s (raw or `denoised`) image, evicting the
    /// least recently used beyond the budget.
    pub fn insert(&self, id: &str, denoised: bool, frame: Arc<Frame>) {
        if frame_bytes(&frame) > self.capacity {
            return;
        }
        let mut entries = self.entries.lock().unwrap();
        entries.retain(|(k, d, _)| !(k == id && *d == denoised));
        entries.push_back((id.to_owned(), denoised, frame));
        let mut total: usize = entries.iter().map(|e| frame_bytes(&e.2)).sum();
        while total > self.capacity {
            let (_, _, old) = entries.pop_front().expect("over capacity, so not empty");
            total -= frame_bytes(&old);
        }
    }

    pub fn forget(&self, id: &str) {
        self.entries.lock().unwrap().retain(|(k, _, _)| k != id);
    }

    pub fn bytes(&self) -> usize {
        self.entries
            .lock()
            .unwrap()
            .iter()
            .map(|e| frame_bytes(&e.2))
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::Image;

    fn frame(pixels: u32) -> Arc<Frame> {
        Arc::new(Frame::whole(
            Image::new(pixels, 1, vec![[0.0; 3]; pixels as usize]),
            1,
            64,
        ))
    }

    #[test]
    fn the_least_recently_used_go_first_and_the_budget_holds() {
        let cache = ResultCache::new(12 * 10);
        let loads = std::cell::Cell::new(0);
        let get = |id: &str, n: u32| {
            cache.get_or_load(id, false, || {
                loads.set(loads.get() + 1);
                Some(frame(n))
            })
        };
        get("a", 4);
        get("b", 4);
        get("a", 4); // a is now the most recent
        get("c", 4); // 12 pixels > 10: b goes
        assert_eq!(loads.get(), 3);
        get("a", 4);
        assert_eq!(loads.get(), 3, "a stayed");
        get("b", 4);
        assert_eq!(loads.get(), 4, "b was evicted");
        assert!(cache.bytes() <= 120);
        // Larger than the whole cache: served, not kept.
        get("huge", 100);
        assert!(cache.bytes() <= 120);
    }
}
