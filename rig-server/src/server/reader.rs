//! The report reader: one thread for a batch report's statistics (bootstrap resampling over
//! the batch's trials, seconds on a big batch), at nice 10 like the HTTP threads. A bounded
//! queue: a request that finds it full is refused with 503 and a `Retry-After`, never held in
//! memory, so a client asking for reports over and over costs one thread, not one per request.
//! (A trial's series is read in a child process instead: see `series`.)

use std::sync::mpsc::{SyncSender, TrySendError, sync_channel};

/// Jobs waiting for the reader at most; one more is refused.
pub const QUEUE: usize = 16;

type Job = Box<dyn FnOnce() + Send>;

/// Hands work to the reader thread.
#[derive(Clone)]
pub struct Reader {
    jobs: SyncSender<Job>,
}

/// The reader's queue is full, or the reader is gone.
#[derive(Debug, thiserror::Error)]
#[error("the server is busy ({QUEUE} reads waiting); retry in a second")]
pub struct Busy;

impl Reader {
    /// Start the reader thread.
    pub fn start() -> std::io::Result<Self> {
        let (jobs, queue) = sync_channel::<Job>(QUEUE);
        std::thread::Builder::new()
            .name("archive-reader".into())
            .spawn(move || {
                rig_host::pacing::set_nice(10);
                for job in queue {
                    job();
                }
            })?;
        Ok(Self { jobs })
    }

    /// Run `f` on the reader and wait for its answer without holding an async worker. `Err` if
    /// the queue is full; `Ok(Err(_))` if `f` panicked (the reader lives on).
    pub async fn run<R: Send + 'static>(
        &self,
        f: impl FnOnce() -> R + Send + 'static,
    ) -> Result<Result<R, tokio::sync::oneshot::error::RecvError>, Busy> {
        let (tx, rx) = tokio::sync::oneshot::channel();
        let job: Job = Box::new(move || {
            if let Ok(r) = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
                let _ = tx.send(r);
            }
        });
        match self.jobs.try_send(job) {
            Ok(()) => Ok(rx.await),
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => Err(Busy),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn the_reader_runs_at_nice_10() {
        let reader = Reader::start().unwrap();
        // SAFETY: getpriority only reads the calling thread's nice value.
        let nice = reader
            .run(|| unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) })
            .await
            .unwrap()
            .unwrap();
        assert_eq!(nice, 10);
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_full_queue_is_refused_not_held_and_a_panic_is_an_error_not_a_dead_reader() {
        let reader = Reader::start().unwrap();
        let (hold, held) = std::sync::mpsc::channel::<()>();
        let (started, running) = std::sync::mpsc::channel::<()>();
        // One job holds the reader; its queue is then filled; the next request is refused.
        let first = tokio::spawn({
            let r = reader.clone();
            async move {
                r.run(move || {
                    started.send(()).unwrap();
                    held.recv().is_ok()
                })
                .await
            }
        });
        running.recv().unwrap();
        let mut queued = 0;
        while reader.jobs.try_send(Box::new(|| {})).is_ok() {
            queued += 1;
        }
        assert_eq!(queued, QUEUE);
        assert!(matches!(reader.run(|| 2).await, Err(Busy)));
        hold.send(()).unwrap();
        assert!(first.await.unwrap().unwrap().unwrap());
        // The queued ones drain; then a panicking read is an error and the reader lives on.
        let panicked = loop {
            match reader.run(|| panic!("a bad archive")).await {
                Ok(answer) => break answer,
                Err(Busy) => tokio::time::sleep(std::time::Duration::from_millis(1)).await,
            }
        };
        assert!(panicked.is_err());
        assert_eq!(reader.run(|| 3).await.unwrap().unwrap(), 3);
    }
}
