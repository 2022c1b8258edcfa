//! The samples a synthesis may move (its support), chosen in one parallel pass: inside the box of
//! the moving lines grown by their reach, in front of the head (within an angle of the nose about
//! the head's own vertical axis), and nearer than the reach to a moving line. The three tests of
//! `faceexpr.synthesis.surface.prepare`, which used to run as NumPy passes over every decoded row.
//! Each kept sample also gets its angular fade (1 up to `fade_angle`, 0 at `max_angle`).

use super::compose::cosine_fade;
use super::lines::nearest_distance_below_into;
use crate::error::{Error, Result};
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
/// or the segments [`super::lines::nearest_distance_into`] refuses.
pub fn select_support(points: &[f32], q: &SupportQuery<'_>) -> Result<Support> {
    if !points.len().is_multiple_of(3) {
        return Err(Error::invalid(
            "points",
            format!("need M * 3 values, got {}", points.len()),
        ));
    }
    let query = q.lo.iter().chain(&q.hi).chain(&q.origin).chain(&q.forward);
    if query.chain([&q.max_angle, &q.fade_angle]).any(|v| !v.is_finite()) || !q.reach.is_finite() {
        return Err(Error::invalid("query", "box, axis, angle and reach must be finite"));
    }
    let (o, f) = (q.origin, q.forward);
    let cos_max = q.max_angle.cos();
    // a point whose angle is surely below `fade_angle` has weight 1 whatever the exact angle
    // (most of the face): its atan2 is skipped. Only a fade angle in [0, pi] makes the cosine
    // test equivalent to the angle's (cos decreases there), and only one up to `max_angle` keeps
    // such a point inside the angle test too
    let cos_fade = ((0.0..=std::f64::consts::PI).contains(&q.fade_angle) && q.fade_angle <= q.max_angle)
        .then(|| q.fade_angle.cos());
    // the horizontal offset of a point from the axis, along and across the forward direction
    let offset = |p: &[f32]| {
        let (dx, dz) = (p[0] as f64 - o[0], p[2] as f64 - o[2]);
        (dx * f[0] + dz * f[2], dx * f[2] - dz * f[0])
    };
    // inside the box and not clearly behind the angle (a test without atan2 that keeps every
    // point the exact test below could keep), in index order
    let front: Vec<i64> = points
        .par_chunks_exact(3)
        .enumerate()
        .filter_map(|(k, p)| {
            let inside = (0..3).all(|c| (p[c] as f64) >= q.lo[c] && (p[c] as f64) <= q.hi[c]);
            if !inside {
                return None; // NaN compares false: voids are never inside
            }
            let (c, s) = offset(p);
            // sqrt rather than libm's hypot (several times slower): within an ulp of it, far
            // inside the tolerance
            let rho = (c * c + s * s).sqrt();
            (c >= rho * cos_max - 1e-9 * (rho + 1.0)).then_some(k as i64)
        })
        .collect();
    let xyz: Vec<f32> = front
        .iter()
        .flat_map(|&k| {
            let k = k as usize * 3;
            [points[k], points[k + 1], points[k + 2]]
        })
        .collect();
    let mut near = vec![0.0f32; front.len()];
    // (a reach of 0 or less keeps nothing: every `near` stays 0)
    if !front.is_empty() && q.reach > 0.0 {
        // only "nearer than the reach" matters here: the segments stop once a block is
        nearest_distance_below_into(&xyz, q.segments, q.reach, &mut near)?;
    }
    // within the reach, then the exact angle test and the fade
    let kept: Vec<(i64, f64)> = near
        .par_iter()
        .enumerate()
        .filter(|&(_, &d)| d < q.reach)
        .filter_map(|(m, _)| {
            let (c, s) = offset(&xyz[m * 3..m * 3 + 3]);
            if let Some(cf) = cos_fade {
                // the same margin as the box pass's, on the other side: cos(angle) well above
                // cos(fade_angle)
                let rho = (c * c + s * s).sqrt();
                if c > rho * cf + 1e-9 * (rho + 1.0) {
                    return Some((m as i64, 1.0));
                }
            }
            let ang = s.atan2(c).abs();
            (ang < q.max_angle).then(|| (m as i64, cosine_fade(ang, q.fade_angle, q.max_angle)))
        })
        .collect();
    let mut out = Support {
        index: Vec::with_capacity(kept.len()),
        weight: Vec::with_capacity(kept.len()),
        points: Vec::with_capacity(kept.len() * 3),
    };
    for &(m, weight) in &kept {
        let m = m as usize;
        out.index.push(front[m]);
        out.weight.push(weight);
        out.points.extend_from_slice(&xyz[m * 3..m * 3 + 3]);
    }
    Ok(out)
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
}
