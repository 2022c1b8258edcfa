//! The samples a synthesis may move (its support), chosen in one parallel pass: inside the box of
//! the moving lines grown by their reach, in front of the head (within an angle of the nose about
//! the head's own vertical axis), and nearer than the reach to a moving line. The three tests of
//! `faceexpr.synthesis.surface.prepare`, which used to run as NumPy passes over every decoded row.
//! Each kept sample also gets its angular fade (1 up to `fade_angle`, 0 at `max_angle`).

use super::compose::cosine_fade;
use super::lines::{Segments, BLOCK};
use crate::error::{Error, Result};
use crate::grid::CylGrid;
use crate::scan::{column_trig, decode_row};
use rayon::prelude::*;

/// What selects the support.
#[derive(Clone, Copy, Debug)]
pub struct SupportQuery<'a> {
    /// Box (mm): a point is inside when `lo <= p <= hi` per coordinate (compared in f64).
    pub lo: [f64; 3],
    pub hi: [f64; 3],
    /// A point of the head's vertical axis (its y is ignored) and the horizontal unit vector
    /// towards the nose.
    pub origin: [f64; 3],
    pub forward: [f64; 3],
    /// Points at an angle (rad, about the axis from `forward`) of this or more are left out.
    pub max_angle: f64,
    /// The angle (rad) where the angular fade starts: [`super::cosine_fade`] of the angle from
    /// here to `max_angle`.
    pub fade_angle: f64,
    /// The moving lines' neutral segments: points at a distance of `reach` or more from all of them
    /// are left out (the distance of [`super::lines::nearest_distance_into`], compared in f32).
    pub segments: &'a [[[f64; 3]; 2]],
    pub reach: f32,
}

/// The support among `points` (`M * 3` f32, NaN for voids): the indices (ascending), each one's
/// angular fade (the half-cosine of its angle from the forward direction, `|atan2|` of its
/// horizontal offset from the axis in f64, from `fade_angle` to `max_angle`) and its point.
pub struct Support {
    pub index: Vec<i64>,
    pub weight: Vec<f64>,
    pub points: Vec<f32>,
}

/// Choose the support (see [`SupportQuery`]). Errors: points not `M * 3`, a non-finite query,
/// or (with a reach above 0) segments [`super::lines::nearest_distance_into`] refuses.
pub fn select_support(points: &[f32], q: &SupportQuery<'_>) -> Result<Support> {
    if !points.len().is_multiple_of(3) {
        return Err(Error::invalid(
            "points",
            format!("need M * 3 values, got {}", points.len()),
        ));
    }
    // one pass: each task takes a run of points, block by block, in index order (so the
    // concatenation is ascending and the same for any thread count)
    select_with(q, points.par_chunks(3 * CHUNK).enumerate(), |(c, pts), test, segs| {
        select_chunk(pts, c * CHUNK, test, segs)
    })
}

/// The checks and the pass both entries share: `tasks` (in index order) each select their run
/// of points with `select`; the runs' supports concatenated.
fn select_with<I, F>(q: &SupportQuery<'_>, tasks: I, select: F) -> Result<Support>
where
    I: IndexedParallelIterator,
    F: Fn(I::Item, &Tests<'_>, &Segments) -> Support + Sync + Send,
{
    let query = q.lo.iter().chain(&q.hi).chain(&q.origin).chain(&q.forward);
    if query.chain([&q.max_angle, &q.fade_angle]).any(|v| !v.is_finite()) || !q.reach.is_finite() {
        return Err(Error::invalid("query", "box, axis, angle and reach must be finite"));
    }
    let test = Tests::of(q);
    // (a reach of 0 or less keeps nothing)
    if q.reach <= 0.0 {
        return Ok(Support {
            index: Vec::new(),
            weight: Vec::new(),
            points: Vec::new(),
        });
    }
    let segs = Segments::new(q.segments)?;
    let parts: Vec<Support> = tasks.map(|t| select(t, &test, &segs)).collect();
    let k: usize = parts.iter().map(|s| s.index.len()).sum();
    let mut out = Support {
        index: Vec::with_capacity(k),
        weight: Vec::with_capacity(k),
        points: Vec::with_capacity(3 * k),
    };
    for s in parts {
        out.index.extend_from_slice(&s.index);
        out.weight.extend_from_slice(&s.weight);
        out.points.extend_from_slice(&s.points);
    }
    Ok(out)
}

/// [`select_support`] of the samples of a range image (`grid`, `range` `n_height * n_theta`,
/// NaN voids), each row decoded as [`crate::scan::points_into`] decodes it (the same points, so
/// the same support as `select_support` of `points_into`'s output), a few rows at a time inside
/// the pass instead of into an array of every sample. Indices are flat `row * n_theta + col`.
/// Errors: those of `select_support`, a range that does not fit the grid or an invalid grid.
pub fn select_support_of_rows(grid: &CylGrid, range: &[f32], q: &SupportQuery<'_>) -> Result<Support> {
    grid.validate()?;
    let w = grid.n_theta;
    if range.len() != grid.len() {
        return Err(Error::invalid(
            "range",
            format!("has {} values, the grid needs {}", range.len(), grid.len()),
        ));
    }
    let trig = column_trig(grid);
    let rows = (CHUNK / w).max(1);
    select_with(q, range.par_chunks(rows * w).enumerate(), |(c, src), test, segs| {
        let mut pts = vec![0.0f32; src.len() * 3];
        for (k, (srow, drow)) in src.chunks(w).zip(pts.chunks_mut(w * 3)).enumerate() {
            decode_row(grid, &trig, c * rows + k, srow, drow);
        }
        select_chunk(&pts, c * rows * w, test, segs)
    })
}

/// Points per task of [`select_support`]: whole blocks of the nearest-distance kernel (a few
/// rows of a 512-wide scan).
const CHUNK: usize = 64 * BLOCK;

/// The per-point tests of a [`SupportQuery`], their constants computed once.
struct Tests<'a> {
    q: &'a SupportQuery<'a>,
    cos_max: f64,
    /// `cos(fade_angle)` where a cosine test can stand for the angle's (see [`Tests::of`]).
    cos_fade: Option<f64>,
}

impl<'a> Tests<'a> {
    fn of(q: &'a SupportQuery<'a>) -> Self {
        // a point whose angle is surely below `fade_angle` has weight 1 whatever the exact angle
        // (most of the face): its atan2 is skipped. Only a fade angle in [0, pi] makes the cosine
        // test equivalent to the angle's (cos decreases there), and only one up to `max_angle`
        // keeps such a point inside the angle test too
        let cos_fade = ((0.0..=std::f64::consts::PI).contains(&q.fade_angle) && q.fade_angle <= q.max_angle)
            .then(|| q.fade_angle.cos());
        Tests {
            q,
            cos_max: q.max_angle.cos(),
            cos_fade,
        }
    }

    /// The horizontal offset of a point from the axis, along and across the forward direction.
    #[inline(always)]
    fn offset(&self, p: &[f32]) -> (f64, f64) {
        let (o, f) = (self.q.origin, self.q.forward);
        let (dx, dz) = (p[0] as f64 - o[0], p[2] as f64 - o[2]);
        (dx * f[0] + dz * f[2], dx * f[2] - dz * f[0])
    }

    /// Inside the box and not clearly behind the angle: a test without atan2 that keeps every
    /// point the exact test of [`Tests::fade`] could keep.
    #[inline(always)]
    fn in_front(&self, p: &[f32]) -> bool {
        let (lo, hi) = (self.q.lo, self.q.hi);
        let inside = (0..3).all(|c| (p[c] as f64) >= lo[c] && (p[c] as f64) <= hi[c]);
        if !inside {
            return false; // NaN compares false: voids are never inside
        }
        let (c, s) = self.offset(p);
        // sqrt rather than libm's hypot (several times slower): within an ulp of it, far inside
        // the tolerance
        let rho = (c * c + s * s).sqrt();
        c >= rho * self.cos_max - 1e-9 * (rho + 1.0)
    }

    /// The exact angle test and the angular fade of a point within the reach: `None` when its
    /// angle is `max_angle` or more.
    #[inline(always)]
    fn fade(&self, p: &[f32]) -> Option<f64> {
        let q = self.q;
        let (c, s) = self.offset(p);
        if let Some(cf) = self.cos_fade {
            // the same margin as `in_front`'s, on the other side: cos(angle) well above
            // cos(fade_angle)
            let rho = (c * c + s * s).sqrt();
            if c > rho * cf + 1e-9 * (rho + 1.0) {
                return Some(1.0);
            }
        }
        let ang = s.atan2(c).abs();
        (ang < q.max_angle).then(|| cosine_fade(ang, q.fade_angle, q.max_angle))
    }
}

/// The support among one run of points (`pts`, the first at index `first`): the points in front
/// gathered a block at a time (structure of arrays), their nearest distance tested against the
/// reach, then the exact angle and the fade.
fn select_chunk(pts: &[f32], first: usize, test: &Tests<'_>, segs: &Segments) -> Support {
    let mut out = Support {
        index: Vec::new(),
        weight: Vec::new(),
        points: Vec::new(),
    };
    let mut x = [[0.0f32; BLOCK]; 3];
    let mut at = [0usize; BLOCK];
    let mut n = 0;
    let flush = |x: &[[f32; BLOCK]; 3], at: &[usize; BLOCK], n: usize, out: &mut Support| {
        let mut within = [false; BLOCK];
        segs.any_within(x, n, test.q.reach, &mut within);
        for k in 0..n {
            if !within[k] {
                continue;
            }
            let p = [x[0][k], x[1][k], x[2][k]];
            if let Some(w) = test.fade(&p) {
                out.index.push(at[k] as i64);
                out.weight.push(w);
                out.points.extend_from_slice(&p);
            }
        }
    };
    for (k, p) in pts.chunks_exact(3).enumerate() {
        if !test.in_front(p) {
            continue;
        }
        (x[0][n], x[1][n], x[2][n], at[n]) = (p[0], p[1], p[2], first + k);
        n += 1;
        if n == BLOCK {
            flush(&x, &at, n, &mut out);
            n = 0;
        }
    }
    if n > 0 {
        flush(&x, &at, n, &mut out);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_angle_and_reach_each_leave_points_out() {
        let seg = [[[0.0, 0.0, 50.0], [0.0, 10.0, 50.0]]];
        let q = SupportQuery {
            lo: [-60.0, -20.0, -60.0],
            hi: [60.0, 30.0, 60.0],
            origin: [0.0, 0.0, 0.0],
            forward: [0.0, 0.0, 1.0],
            max_angle: 1.0,
            fade_angle: 0.05,
            segments: &seg,
            reach: 20.0,
        };
        let pts = [
            0.0,
            5.0,
            55.0, // kept: in front, 5 mm from the line
            0.0,
            50.0,
            55.0, // above the box
            -50.0,
            5.0,
            -5.0, // behind (angle > 1 rad)
            40.0,
            5.0,
            40.0, // in front, 40 mm from the line
            f32::NAN,
            0.0,
            0.0, // a void
            5.0,
            0.0,
            45.0, // kept
        ];
        let s = select_support(&pts, &q).unwrap();
        assert_eq!(s.index, vec![0, 5]);
        // the first point is straight ahead (weight 1), the last just past the fade's start
        assert_eq!(s.weight[0], 1.0);
        assert_eq!(s.weight[1], cosine_fade((5.0f64).atan2(45.0), 0.05, 1.0));
        assert!(s.weight[1] > 0.9 && s.weight[1] < 1.0);
        assert_eq!(s.points, vec![0.0, 5.0, 55.0, 5.0, 0.0, 45.0]);
        assert!(select_support(&pts[..4], &q).is_err());
        let bad = SupportQuery {
            max_angle: f64::NAN,
            ..q
        };
        assert!(select_support(&pts, &bad).is_err());
    }

    /// Many chunks of points (a pseudo-random cloud about a head-sized box, voids among them)
    /// against the three tests written out point by point: the same indices, weights and points.
    #[test]
    fn the_blocked_pass_keeps_what_each_test_alone_keeps() {
        let segs = [
            [[0.0, 0.0, 60.0], [10.0, 20.0, 55.0]],
            [[-30.0, -10.0, 40.0], [-25.0, 15.0, 50.0]],
            [[20.0, -30.0, 45.0], [35.0, -20.0, 30.0]],
        ];
        let q = SupportQuery {
            lo: [-70.0, -50.0, -70.0],
            hi: [70.0, 40.0, 70.0],
            origin: [2.0, 0.0, -3.0],
            forward: [0.0, 0.0, 1.0],
            max_angle: 1.4,
            fade_angle: 0.9,
            segments: &segs,
            reach: 25.0,
        };
        let mut state = 12345u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        let n = 3 * CHUNK + 77;
        let mut pts = Vec::with_capacity(3 * n);
        for k in 0..n {
            let p = [160.0 * next() - 80.0, 100.0 * next() - 60.0, 160.0 * next() - 80.0];
            pts.extend_from_slice(&if k % 97 == 0 { [f32::NAN; 3] } else { p });
        }
        let got = select_support(&pts, &q).unwrap();
        let mut near = vec![0.0f32; n];
        let finite: Vec<f32> = pts.iter().map(|v| if v.is_finite() { *v } else { 0.0 }).collect();
        super::super::lines::nearest_distance_into(&finite, &segs, &mut near).unwrap();
        let (mut index, mut weight, mut points) = (vec![], vec![], vec![]);
        for k in 0..n {
            let p = &pts[3 * k..3 * k + 3];
            let inside = (0..3).all(|c| (p[c] as f64) >= q.lo[c] && (p[c] as f64) <= q.hi[c]);
            let (dx, dz) = (p[0] as f64 - q.origin[0], p[2] as f64 - q.origin[2]);
            let ang = dx.atan2(dz).abs(); // forward is +z
            if inside && near[k] < q.reach && ang < q.max_angle {
                index.push(k as i64);
                weight.push(cosine_fade(ang, q.fade_angle, q.max_angle));
                points.extend_from_slice(p);
            }
        }
        assert!(index.len() > 100 && index.len() < n / 2, "{} of {n}", index.len());
        assert_eq!(got.index, index);
        assert_eq!(got.points, points);
        for (a, b) in got.weight.iter().zip(&weight) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
    }
}
