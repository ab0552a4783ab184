//! The one poison-ignoring lock of the workspace.
//!
//! A `Mutex` is poisoned when a thread panicked while holding it. Every shared value in
//! navtwin (a simulated world, a recording's buffer, a link's peers, a robot's latest
//! state) is whole after each statement that changes it, so a panic elsewhere leaves it
//! usable: the panic is reported where it happened, and the other threads carry on with
//! the data rather than panic in turn. It lives in core, the crate every other one
//! depends on, because a lock is neither I/O nor a clock (the core stays pure).

use std::sync::{Mutex, MutexGuard, PoisonError};

/// Locks `m`, taking the data of a poisoned mutex as it is.
pub fn lock<T: ?Sized>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// The data of `m`, poisoned or not.
pub fn into_inner<T>(m: Mutex<T>) -> T {
    m.into_inner().unwrap_or_else(PoisonError::into_inner)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_poisoned_mutex_still_hands_out_its_data() {
        let m = std::sync::Arc::new(Mutex::new(1));
        let held = std::sync::Arc::clone(&m);
        let panicked = std::thread::spawn(move || {
            let mut g = held.lock().unwrap();
            *g = 2;
            panic!("poison it");
        })
        .join();
        assert!(panicked.is_err() && m.is_poisoned());
        assert_eq!(*lock(&m), 2);
        let m = std::sync::Arc::into_inner(m).unwrap();
        assert_eq!(into_inner(m), 2);
    }
}
