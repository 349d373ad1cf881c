//! Archive reads: the trials' MCAP files, batch reports (one at a time, on the report
//! reader) and the series the page charts (child processes, bounded, finished ones cached).

use std::path::PathBuf;
use std::sync::Mutex;

use crate::server::reader::Reader;

/// What reads the archives needs.
pub struct Archive {
    /// Where MCAP files go.
    pub mcap_dir: PathBuf,
    /// Batch reports, one at a time.
    pub reader: Reader,
    /// Series requests running or waiting, at most `SERIES_AT_ONCE + SERIES_WAITING`.
    pub series_admitted: tokio::sync::Semaphore,
    /// Series reads running now (child processes), at most `SERIES_AT_ONCE`.
    pub series_running: tokio::sync::Semaphore,
    /// Series answers of finished trials (innermost).
    pub series_cache: Mutex<SeriesCache>,
}

/// Series reads running at once at most; another waits, and beyond [`SERIES_WAITING`] waiting
/// it is refused with 503.
pub const SERIES_AT_ONCE: usize = 2;
/// Series requests that may wait for a slot.
pub const SERIES_WAITING: usize = 16;

impl Archive {
    /// Reads of the archives in `mcap_dir`, with its report reader started.
    pub fn start(mcap_dir: PathBuf) -> std::io::Result<Self> {
        Ok(Self {
            mcap_dir,
            reader: Reader::start()?,
            series_admitted: tokio::sync::Semaphore::new(SERIES_AT_ONCE + SERIES_WAITING),
            series_running: tokio::sync::Semaphore::new(SERIES_AT_ONCE),
            series_cache: Mutex::new(SeriesCache::default()),
        })
    }
}

/// Bytes of answers [`SeriesCache`] keeps at most.
pub const CACHE_BYTES: usize = 64 << 20;

/// Answers already given for finished trials, whose archives no longer change: the page asks
/// for the same series again (the attitude toggle, an overlay, a reload), and a client polling
/// one trial's series costs a copy instead of a decode. Oldest out first, by bytes.
#[derive(Default)]
pub struct SeriesCache {
    entries: std::collections::VecDeque<((String, usize), axum::body::Bytes)>,
    bytes: usize,
}

impl SeriesCache {
    /// The answer for `(trial, max_points)`, if kept.
    pub fn get(&self, id: &str, max_points: usize) -> Option<axum::body::Bytes> {
        self.entries
            .iter()
            .find(|((i, m), _)| i == id && *m == max_points)
            .map(|(_, b)| b.clone())
    }

    /// Keep an answer, dropping the oldest until they fit in [`CACHE_BYTES`] (one larger than
    /// that is not kept).
    pub fn put(&mut self, id: &str, max_points: usize, body: axum::body::Bytes) {
        if body.len() > CACHE_BYTES || self.get(id, max_points).is_some() {
            return;
        }
        self.bytes += body.len();
        self.entries.push_back(((id.to_string(), max_points), body));
        while self.bytes > CACHE_BYTES {
            let Some((_, old)) = self.entries.pop_front() else {
                break;
            };
            self.bytes -= old.len();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cache_keeps_answers_within_its_byte_budget_oldest_out_first() {
        let mut c = SeriesCache::default();
        let third = axum::body::Bytes::from(vec![0u8; CACHE_BYTES / 3]);
        for id in ["a", "b", "c"] {
            c.put(id, 2000, third.clone());
        }
        assert!(c.get("a", 2000).is_some() && c.get("a", 200).is_none());
        c.put("d", 2000, third.clone());
        assert!(c.get("a", 2000).is_none(), "the oldest went");
        assert!(["b", "c", "d"].iter().all(|id| c.get(id, 2000).is_some()));
        assert!(c.bytes <= CACHE_BYTES);
        c.put(
            "huge",
            10,
            axum::body::Bytes::from(vec![0u8; CACHE_BYTES + 1]),
        );
        assert!(c.get("huge", 10).is_none());
        assert_eq!(c.bytes, 3 * third.len());
    }
}
