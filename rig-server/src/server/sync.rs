//! The server's one lock helper.

use std::sync::{Mutex, MutexGuard, PoisonError};

/// A poisoned lock only means a thread panicked mid-update; the data is still the best we have.
pub fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}
