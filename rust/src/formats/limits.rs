//! The decoded-size policy shared by every reader (docs/spec/decoded-size.md).
//!
//! A reader learns from a header how much it will decode; a hostile header (or an RLE stream
//! whose scanlines all point at one run) can claim far more than the file holds. So every reader
//! computes the decoded size from the header alone, checks it against a [`Limits`] budget and
//! only then allocates, with a fallible allocation ([`zeroed`]) so that even a size inside the
//! budget that the machine cannot give is an error, never an abort of the process.

use crate::error::{Error, Result};
use crate::grid::MAX_SAMPLES;

/// Default budget: 2^26 samples (pixels) per image, 8192 x 8192. A Cyberware head is
/// 512 x 512 (2^18) and the largest scanners write 2^22; 2^26 float32 is 256 MiB.
pub const DEFAULT_MAX_SAMPLES: usize = 1 << 26;

/// How much a reader may decode. `max_samples` counts grid samples (pixels), whatever the
/// channels: an SGI texture has at most 4 one-byte channels, an EXR scan at most
/// [`MAX_EXR_CHANNELS`] channels of at most 4 bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    pub max_samples: usize,
}

/// Channels an EXR layer may have (faceexpr writes `radius`, `R`, `G`, `B`).
pub const MAX_EXR_CHANNELS: usize = 16;

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_samples: DEFAULT_MAX_SAMPLES,
        }
    }
}

impl Limits {
    /// A budget of `max_samples` samples, 1 ..= [`MAX_SAMPLES`] (the hard cap of every grid).
    pub fn new(max_samples: usize) -> Result<Self> {
        if max_samples == 0 || max_samples > MAX_SAMPLES {
            return Err(Error::invalid(
                "max_samples",
                format!("must be in 1..={MAX_SAMPLES}, got {max_samples}"),
            ));
        }
        Ok(Limits { max_samples })
    }

    /// `Limits::new(n)` for `Some(n)`, the default for `None` (the bindings' keyword).
    pub fn from_option(max_samples: Option<usize>) -> Result<Self> {
        max_samples.map_or(Ok(Limits::default()), Limits::new)
    }

    /// Check a `width x height` image claimed by a header (`what` names the format and the
    /// fields, `offset` is where the size is stored) before anything of that size is allocated.
    /// Returns the sample count.
    pub fn check(&self, what: &str, offset: Option<u64>, width: u64, height: u64) -> Result<usize> {
        let n = width.checked_mul(height);
        match n {
            Some(n) if n <= self.max_samples as u64 => Ok(n as usize),
            _ => Err(Error::format(
                offset,
                format!(
                    "{what} {width} x {height} decodes to {} samples, over the limit of {} \
                     (max_samples; raise it up to {MAX_SAMPLES} for a file you trust)",
                    n.map_or_else(|| "more than 2^64".to_string(), |n| n.to_string()),
                    self.max_samples
                ),
            )),
        }
    }
}

/// A zeroed `Vec` of `n` values, or an out-of-memory I/O error (Python `MemoryError`) instead
/// of the allocator aborting the process.
pub fn zeroed<T: Clone + Default>(what: &str, n: usize) -> Result<Vec<T>> {
    let mut v: Vec<T> = Vec::new();
    v.try_reserve_exact(n).map_err(|_| {
        Error::from(std::io::Error::new(
            std::io::ErrorKind::OutOfMemory,
            format!(
                "{what}: {n} values ({} bytes) cannot be allocated",
                n.saturating_mul(size_of::<T>())
            ),
        ))
    })?;
    v.resize(n, T::default());
    Ok(v)
}

/// Check that `bytes` of address space can be had right now, for a decoder that allocates
/// infallibly (the exr crate's `vec!`s): reserve them (without touching the pages) and give
/// them back. An out-of-memory I/O error (`MemoryError`) when they cannot, instead of the
/// allocator aborting the process inside the decoder a moment later. Under `RLIMIT_AS` or with
/// overcommit off this is what decides; with overcommit on, nothing fails here or there.
pub fn probe_allocation(what: &str, bytes: usize) -> Result<()> {
    let mut v: Vec<u8> = Vec::new();
    let reserved = v.try_reserve_exact(bytes);
    // the reservation is never used: without this an optimised build may drop the allocation and
    // report success (seen: `cargo test --release` passed a 2^63-byte probe)
    std::hint::black_box(&mut v);
    reserved.map_err(|_| {
        Error::from(std::io::Error::new(
            std::io::ErrorKind::OutOfMemory,
            format!("{what}: {bytes} bytes cannot be allocated"),
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn budget_bounds_and_messages() {
        assert!(Limits::new(0).is_err());
        assert!(Limits::new(MAX_SAMPLES + 1).is_err());
        assert_eq!(Limits::from_option(None).unwrap(), Limits::default());
        let l = Limits::new(100).unwrap();
        assert_eq!(l.check("img", Some(6), 10, 10).unwrap(), 100);
        match l.check("SGI image", Some(6), 11, 10) {
            Err(Error::Format {
                offset: Some(6), msg, ..
            }) => {
                assert!(msg.contains("110 samples") && msg.contains("limit of 100"), "{msg}")
            }
            other => panic!("{other:?}"),
        }
        assert!(l.check("x", None, u64::MAX, u64::MAX).is_err());
    }

    #[test]
    fn impossible_allocation_is_an_error() {
        match zeroed::<u64>("test", usize::MAX / 4) {
            Err(Error::Io { source, .. }) => assert_eq!(source.kind(), std::io::ErrorKind::OutOfMemory),
            other => panic!("{:?}", other.map(|v| v.len())),
        }
        assert_eq!(zeroed::<u8>("t", 3).unwrap(), vec![0, 0, 0]);
        assert!(probe_allocation("t", 1 << 20).is_ok());
        match probe_allocation("huge", usize::MAX / 2) {
            Err(Error::Io { source, .. }) => {
                assert_eq!(source.kind(), std::io::ErrorKind::OutOfMemory)
            }
            other => panic!("{other:?}"),
        }
    }
}
