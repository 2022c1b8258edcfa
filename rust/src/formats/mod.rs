//! File formats of cylindrical scans: Cyberware Echo (with its SGI colour companion) and
//! OpenEXR. Each codec works on bytes or a path and returns typed [`crate::Error`]s naming the
//! file and the byte offset or key; nothing here panics on hostile input or allocates more than
//! its [`limits::Limits`] budget (default [`limits::DEFAULT_MAX_SAMPLES`] samples, hard cap
//! [`crate::grid::MAX_SAMPLES`]) because a header says so (docs/spec/decoded-size.md).

pub mod echo;
pub mod exr;
pub mod limits;
pub mod sgi;
pub mod text;

use crate::error::Result;
use std::io::Write;
use std::path::Path;

/// Write `bytes` to `path` atomically: a temporary file in the same folder, then a rename, so a
/// failure never leaves a partial file at `path`.
pub fn write_atomic(path: impl AsRef<Path>, bytes: &[u8]) -> Result<()> {
    let path = path.as_ref();
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    // pid + a per-process counter: two threads writing the same target must not share a
    // temporary file (one would rename the other's half-written bytes into place)
    static COUNTER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let k = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = dir.join(format!(".{name}.{}.{k}.tmp", std::process::id()));
    let res = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = res {
        let _ = std::fs::remove_file(&tmp);
        return Err(crate::Error::from(e).with_path(path));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_or_leaves_nothing() {
        let dir = std::env::temp_dir().join(format!("faceexpr-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.bin");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        // a directory in the way: an Io error naming the path, the temp file removed
        let d = dir.join("sub");
        std::fs::create_dir_all(&d).unwrap();
        match write_atomic(&d, b"x") {
            Err(crate::Error::Io { path: Some(q), .. }) => assert_eq!(q, d),
            other => panic!("{other:?}"),
        }
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 2, "{names:?}");
        assert!(write_atomic(dir.join("missing/x.bin"), b"x").is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
