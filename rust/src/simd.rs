//! Run-time choice of the SIMD path of every dispatched kernel, in one place.
//!
//! Levels: [`Level::Portable`] (what any CPU runs), [`Level::Avx2`] (AVX2 + FMA) and
//! [`Level::Avx512`] (AVX-512 F/BW/VL/DQ with AVX2 + FMA). The environment variable
//! `FACEEXPR_SIMD` = `portable` | `avx2` | `avx512` | `auto` (default `auto`; the older
//! `FACEEXPR_NO_SIMD`, any value, means `portable`) is read once, at the first kernel call.
//! A level the CPU lacks is never run: the request falls back to the best level the CPU has,
//! with one line on stderr and the reason in [`config`]. [`with_level`] (and the Python binding
//! `simd_override`) sets a per-thread override, which tests use to run every path.
//!
//! Each [`Family`] has its own variants (see `docs/architecture.md`, "SIMD dispatch"):
//! * the variants that are the *same Rust source* compiled under other target features
//!   (multiversioning: an `#[inline(always)]` body called from `#[target_feature]` wrappers)
//!   give the same bits as the portable one: Rust never contracts `a * b + c` into an FMA and
//!   calls the same libm functions, so only the instructions differ;
//! * the hand-written AVX2 kernels (the morph field's inner loop, the float32 / RGB warps) use
//!   approximations (log2 / exp2 polynomials, reciprocal square roots refined) or FMA and agree
//!   with the portable path within the spec's tolerance. The morph field's AVX-512 kernel is
//!   hand-written too, with the AVX2 kernel's operations lane for lane (the same bits); the
//!   warps' AVX-512 level runs the hand-written AVX2 rows, the RGB ones loading each pixel's
//!   neighbour pair in one 8-byte load (the same bits).

use std::cell::Cell;
use std::sync::OnceLock;

/// A SIMD level, ordered: a CPU that runs one runs those below it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Level {
    /// Plain Rust for the baseline target (SSE2 on x86-64).
    Portable,
    /// AVX2 + FMA.
    Avx2,
    /// AVX-512 F, BW, VL, DQ (with AVX2 + FMA).
    Avx512,
}

impl Level {
    /// Every level, lowest first.
    pub const ALL: [Level; 3] = [Level::Portable, Level::Avx2, Level::Avx512];

    /// `portable`, `avx2` or `avx512`.
    pub fn name(self) -> &'static str {
        match self {
            Level::Portable => "portable",
            Level::Avx2 => "avx2",
            Level::Avx512 => "avx512",
        }
    }

    /// The level of a name (as [`Level::name`] gives it).
    pub fn parse(s: &str) -> Option<Level> {
        Level::ALL
            .into_iter()
            .find(|l| l.name() == s.trim().to_ascii_lowercase())
    }

    /// Whether this CPU can run the level (the run-time check, `is_x86_feature_detected!`).
    pub fn supported(self) -> bool {
        match self {
            Level::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Level::Avx2 => is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
            #[cfg(target_arch = "x86_64")]
            Level::Avx512 => {
                Level::Avx2.supported()
                    && is_x86_feature_detected!("avx512f")
                    && is_x86_feature_detected!("avx512bw")
                    && is_x86_feature_detected!("avx512vl")
                    && is_x86_feature_detected!("avx512dq")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }
}

/// The kernel families that choose a path at run time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Family {
    /// The cylindrical Beier-Neely field's inner loop (`morph::kernel`): b = 2 and the other
    /// closed forms, general b, attributes, column windows and the adaptive field's refinement.
    /// AVX2 and AVX-512 are hand-written (the same operations per lane, the same bits).
    MorphField,
    /// The bilinear warps (`morph::warp`): float32 one channel, uint8 RGB, shared taps (AVX2
    /// hand-written), any other layout (one generic body, multiversioned).
    Warp,
    /// The 3-D feature-line field (`deform::lines`): one body, multiversioned.
    Lines3d,
    /// The paper synthesis' per-pixel compose pass (`synth`): one body, multiversioned (its warps
    /// follow [`Family::Warp`]).
    SynthCompose,
    /// The 3-D synthesis' smooth corrections at the support samples (`rbf`, the three-value
    /// Wendland evaluation; `deform::tps`, the thin-plate spline with its branch-free log): one
    /// body each, multiversioned.
    Rbf3d,
}

impl Family {
    /// Every family.
    pub const ALL: [Family; 5] = [
        Family::MorphField,
        Family::Warp,
        Family::Lines3d,
        Family::SynthCompose,
        Family::Rbf3d,
    ];

    /// Its name in [`config`].
    pub fn name(self) -> &'static str {
        match self {
            Family::MorphField => "morph_field",
            Family::Warp => "warp",
            Family::Lines3d => "lines3d",
            Family::SynthCompose => "synth_compose",
            Family::Rbf3d => "rbf3d",
        }
    }

    /// The highest level `auto` picks. Every family's AVX-512 variant was measured no slower
    /// than its AVX2 one on an AVX-512 machine (a Zen 5 EPYC, benchmarks/morph/RESULTS.md
    /// section H), so this is AVX-512 for all; a new hand-written variant starts below its
    /// family's best until it is measured.
    fn auto_ceiling(self) -> Level {
        Level::Avx512
    }

    /// What the variant at `level` is, for [`config`].
    pub fn variant(self, level: Level) -> &'static str {
        match (self, level) {
            (_, Level::Portable) => "portable Rust",
            (Family::MorphField, Level::Avx2) => "hand-written AVX2 + FMA (within tolerance of portable)",
            (Family::Warp, Level::Avx2) => {
                "hand-written AVX2 + FMA for f32 x1 / u8 x3 / shared taps (within tolerance), \
                 the generic rows recompiled (same bits)"
            }
            (Family::MorphField, Level::Avx512) => {
                "hand-written AVX-512 (same bits as the AVX2 kernel; within tolerance of portable)"
            }
            (Family::Warp, Level::Avx512) => {
                "the hand-written AVX2 rows, u8 x3 with AVX-512 neighbour-pair loads (same bits as avx2), \
                 the generic rows compiled for AVX-512 (same bits)"
            }
            (_, _) => "the portable body compiled for this level (same bits as portable)",
        }
    }
}

/// What was asked for: a level or `auto`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Request {
    Auto,
    Level(Level),
}

/// The process-wide choice, made once from the environment.
#[derive(Clone, Debug)]
pub struct Config {
    /// The best level this CPU runs.
    pub detected: Level,
    /// What the environment asked for.
    pub requested: Request,
    /// Where the request came from (`FACEEXPR_SIMD=...`, `FACEEXPR_NO_SIMD`, or `default`).
    pub source: String,
    /// Why the request was not followed as given (an unknown value, a level the CPU lacks).
    pub note: Option<String>,
}

fn from_env() -> Config {
    let detected = Level::ALL
        .into_iter()
        .rev()
        .find(|l| l.supported())
        .unwrap_or(Level::Portable);
    let mut note = None;
    let (requested, source) = match std::env::var("FACEEXPR_SIMD") {
        Ok(v) if v.trim().eq_ignore_ascii_case("auto") || v.trim().is_empty() => {
            (Request::Auto, format!("FACEEXPR_SIMD={v}"))
        }
        Ok(v) => match Level::parse(&v) {
            Some(l) => (Request::Level(l), format!("FACEEXPR_SIMD={v}")),
            None => {
                note = Some(format!(
                    "FACEEXPR_SIMD={v:?} is not one of portable, avx2, avx512, auto: using auto"
                ));
                (Request::Auto, format!("FACEEXPR_SIMD={v}"))
            }
        },
        Err(_) if std::env::var_os("FACEEXPR_NO_SIMD").is_some() => {
            (Request::Level(Level::Portable), "FACEEXPR_NO_SIMD".to_string())
        }
        Err(_) => (Request::Auto, "default".to_string()),
    };
    if let Request::Level(l) = requested {
        if l > detected {
            note = Some(format!(
                "{source} asks for {} but this CPU runs at most {}: using {}",
                l.name(),
                detected.name(),
                detected.name()
            ));
        }
    }
    if let Some(n) = &note {
        eprintln!("faceexpr: {n}");
    }
    Config {
        detected,
        requested,
        source,
        note,
    }
}

/// The process-wide configuration (read from the environment at the first call).
pub fn config() -> &'static Config {
    static CONFIG: OnceLock<Config> = OnceLock::new();
    CONFIG.get_or_init(from_env)
}

thread_local! {
    static OVERRIDE: Cell<Option<Request>> = const { Cell::new(None) };
}

/// The request in force on this thread: its override, else the environment's.
pub fn request() -> Request {
    OVERRIDE.with(|o| o.get()).unwrap_or(config().requested)
}

/// Set (or with `None` clear) this thread's override; returns the previous one. Kernels read
/// the level on the thread that calls them (before any parallel split), so the override
/// applies to every call made from this thread.
pub fn set_override(r: Option<Request>) -> Option<Request> {
    OVERRIDE.with(|o| o.replace(r))
}

/// Run `f` with this thread's request set to `r` (restored afterwards, also on panic).
pub fn with_level<T>(r: Request, f: impl FnOnce() -> T) -> T {
    struct Restore(Option<Request>);
    impl Drop for Restore {
        fn drop(&mut self) {
            set_override(self.0);
        }
    }
    let _restore = Restore(set_override(Some(r)));
    f()
}

/// The level `family` runs at on this thread: the request (auto: the family's best measured
/// variant), never above what the CPU supports.
pub fn level_for(family: Family) -> Level {
    let detected = config().detected;
    match request() {
        Request::Auto => detected.min(family.auto_ceiling()),
        Request::Level(l) => l.min(detected),
    }
}

/// One line for results files: the level each family uses on this thread, the CPU's best and
/// where the request came from, e.g. `morph_field avx2, warp avx2, lines3d avx2, synth_compose
/// avx2 (CPU best: avx2; request: default)`.
pub fn summary() -> String {
    let per: Vec<String> = Family::ALL
        .iter()
        .map(|&f| format!("{} {}", f.name(), level_for(f).name()))
        .collect();
    let c = config();
    let ov = match OVERRIDE.with(|o| o.get()) {
        Some(Request::Auto) => ", this thread: auto".to_string(),
        Some(Request::Level(l)) => format!(", this thread: {}", l.name()),
        None => String::new(),
    };
    format!(
        "{} (CPU best: {}; request: {}{ov})",
        per.join(", "),
        c.detected.name(),
        c.source
    )
}

/// The levels this CPU can run, lowest first (for tests that run every path).
pub fn available() -> Vec<Level> {
    Level::ALL.into_iter().filter(|l| l.supported()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_order() {
        for l in Level::ALL {
            assert_eq!(Level::parse(l.name()), Some(l));
        }
        assert_eq!(Level::parse(" AVX2 "), Some(Level::Avx2));
        assert_eq!(Level::parse("sse"), None);
        assert!(Level::Portable < Level::Avx2 && Level::Avx2 < Level::Avx512);
    }

    #[test]
    fn override_is_per_thread_capped_and_restored() {
        let best = config().detected;
        with_level(Request::Level(Level::Portable), || {
            for f in Family::ALL {
                assert_eq!(level_for(f), Level::Portable);
            }
            // another thread does not see this thread's override
            let other = std::thread::spawn(request).join().unwrap();
            assert_eq!(other, config().requested);
        });
        with_level(Request::Level(Level::Avx512), || {
            // never above what the CPU runs
            assert!(Family::ALL.iter().all(|&f| level_for(f) <= best));
        });
        with_level(Request::Auto, || {
            for f in Family::ALL {
                assert_eq!(level_for(f), best, "{f:?}");
            }
        });
        assert!(Level::Portable.supported());
        assert!(available().contains(&best));
    }

    /// The 3-D field: one body compiled for each level, so the same bits on every path.
    #[test]
    fn lines3d_gives_the_same_bits_on_every_path() {
        use crate::deform::{displacement_into, LinePair3, Params3};
        let lines: Vec<LinePair3> = (0..7)
            .map(|i| {
                let f = i as f64;
                LinePair3 {
                    from: [[f, 2.0 * f - 5.0, 1.0], [f + 9.0, f - 3.0, 2.0 + f]],
                    to: [[f + 0.7, 2.0 * f - 4.6, 1.2], [f + 9.4, f - 3.3, 2.5 + f]],
                    normal: [0.0, 0.0, 1.0],
                    tracked: i != 3,
                }
            })
            .collect();
        let pts: Vec<f32> = (0..3 * 700).map(|i| ((i * 7919) % 401) as f32 * 0.1 - 20.0).collect();
        for b in [2.0, 1.3] {
            let prm = Params3 { a: 2.0, b, p: 0.5 };
            let run = |l: Level| {
                with_level(Request::Level(l), || {
                    let (mut d, mut near) = (vec![0f32; pts.len()], vec![0f32; pts.len() / 3]);
                    displacement_into(&pts, &lines, &prm, &mut d, Some(&mut near)).unwrap();
                    (d, near)
                })
            };
            let want = run(Level::Portable);
            for l in available() {
                assert_eq!(run(l), want, "{l:?}, b = {b}");
            }
        }
    }
}
