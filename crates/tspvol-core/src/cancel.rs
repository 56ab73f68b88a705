//! A cancellation token: a shared flag that long work (a frame, a reference frame, a build)
//! reads at its natural boundaries and stops at with `Error::Interrupted`. Setting it from
//! another thread (a Ctrl-C seen by the caller, a viewer whose client went away) ends the work
//! within one unit of it: a tile of eight rays of an item's image, a ray of the reference
//! image, a leaf of a build. One relaxed load per unit: nothing in the loops over samples.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crate::error::{Error, Result};

/// Clones share the flag.
#[derive(Clone, Debug, Default)]
pub struct Cancel(Arc<AtomicBool>);

impl Cancel {
    /// A token not set.
    pub fn new() -> Cancel {
        Cancel::default()
    }

    /// Asks the work that reads this token to stop.
    pub fn set(&self) {
        self.0.store(true, Ordering::Relaxed);
    }

    /// Whether the work was asked to stop.
    #[inline]
    pub fn is_set(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    /// Whether `other` is a clone of this token (shares its flag).
    pub fn same(&self, other: &Cancel) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }

    /// `Err(Error::Interrupted)` once the token is set.
    #[inline]
    pub fn check(&self) -> Result<()> {
        if self.is_set() {
            Err(Error::Interrupted)
        } else {
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clones_share_the_flag() {
        let a = Cancel::new();
        let b = a.clone();
        assert!(a.check().is_ok());
        b.set();
        assert!(a.is_set());
        assert_eq!(a.check(), Err(Error::Interrupted));
    }
}
