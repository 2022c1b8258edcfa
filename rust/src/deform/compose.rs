//! The per-synthesis glue between the field and the resurfacing, in one native pass each: the
//! support's final displacement from the field, its fade and the correction
//! ([`compose_displacement`]), and the smallest window of the grid the moved samples need
//! ([`support_window`]). Both were whole-array NumPy passes over the support (tens of
//! thousands of samples, several temporaries each) in `faceexpr.synthesis.surface`; they give the
//! same values (the same IEEE operations in the same order).

use super::resurface::Window;
use crate::error::{Error, Result};
use crate::grid::CylGrid;
use rayon::prelude::*;

/// The displacement (`M * 3` f64) of the support samples: `field * weight + correction * weight`
/// per coordinate (`field` `M * 3` f32 from the feature-line field, `weight` `M` its fade,
/// `correction` `M * 3` the smooth correction before the fade, or none), with every move shorter
/// than `zero_mm` (`dx^2 + dy^2 + dz^2 < zero_mm^2`) set to exactly zero, so that the resurfacing
/// keeps those samples bit for bit.
///
/// Errors: lengths that do not match, a non-finite or negative `zero_mm`.
pub fn compose_displacement(
    field: &[f32],
    weight: &[f64],
    correction: Option<&[f64]>,
    zero_mm: f64,
) -> Result<Vec<f64>> {
    let m = weight.len();
    if field.len() != m * 3 {
        return Err(Error::invalid(
            "field",
            format!("has {} values, the {m} weights need {}", field.len(), m * 3),
        ));
    }
    if let Some(c) = correction {
        if c.len() != m * 3 {
            return Err(Error::invalid(
                "correction",
                format!("has {} values, the {m} weights need {}", c.len(), m * 3),
            ));
        }
    }
    if !(zero_mm.is_finite() && zero_mm >= 0.0) {
        return Err(Error::invalid(
            "zero_mm",
            format!("must be finite and >= 0, got {zero_mm}"),
        ));
    }
    let z2 = zero_mm * zero_mm;
    let mut out = vec![0.0f64; m * 3];
    out.par_chunks_mut(3).enumerate().for_each(|(k, o)| {
        let w = weight[k];
        let mut d = [0.0f64; 3];
        for (c, v) in d.iter_mut().enumerate() {
            *v = field[k * 3 + c] as f64 * w;
            if let Some(corr) = correction {
                *v += corr[k * 3 + c] * w;
            }
        }
        if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] >= z2 {
            o.copy_from_slice(&d);
        }
    });
    Ok(out)
}

/// The half-cosine fade of each `x` into `out`: 1 up to `inner`, 0 from `outer` on,
/// `(1 + cos(pi t)) / 2` with `t = (x - inner) / (outer - inner)` between (a step at `inner` when
/// `outer <= inner`). The falloffs of the 3-D synthesis (angle about the head axis, distance to
/// the lines), over every support sample.
pub fn cosine_fade_into(x: &[f64], inner: f64, outer: f64, out: &mut [f64]) -> Result<()> {
    if out.len() != x.len() {
        return Err(Error::invalid(
            "out",
            format!("has {} values for {} inputs", out.len(), x.len()),
        ));
    }
    if !(inner.is_finite() && outer.is_finite()) {
        return Err(Error::invalid(
            "inner",
            format!("inner {inner} and outer {outer} must be finite"),
        ));
    }
    out.par_iter_mut()
        .zip(x.par_iter())
        .for_each(|(o, &v)| *o = cosine_fade(v, inner, outer));
    Ok(())
}

/// One value of [`cosine_fade_into`] (`inner` and `outer` finite). The clamped ends skip the
/// cosine (most support samples are at one end): `(1 + cos 0) / 2` is exactly 1 and
/// `(1 + cos pi) / 2` exactly 0 in f64, so the values are the same bits either way.
#[inline]
pub fn cosine_fade(v: f64, inner: f64, outer: f64) -> f64 {
    let span = outer - inner;
    if span > 0.0 {
        let t = ((v - inner) / span).clamp(0.0, 1.0);
        if t == 0.0 {
            1.0
        } else if t == 1.0 {
            0.0
        } else {
            0.5 * (1.0 + (std::f64::consts::PI * t).cos())
        }
    } else if v <= inner {
        1.0
    } else {
        0.0
    }
}

/// The smallest window that holds every moving sample of `support` (`M` flat indices
/// `row * W + col`; a sample moves when its displacement `disp` (`M * 3`) is not all zero) and
/// where it can go: a margin of the largest move in pixels plus two, the pixel being the smaller
/// of `dy` and the arc of one column at the median radius of every 8th moving sample (a scale
/// for the margin only). Columns wrap on a periodic grid, where the window leaves out the largest
/// run of columns without a moving sample. `None` when nothing moves.
///
/// Errors: lengths that do not match, a non-finite displacement, a support index outside the grid.
pub fn support_window(grid: &CylGrid, range: &[f32], support: &[i64], disp: &[f64]) -> Result<Option<Window>> {
    grid.validate()?;
    let (h, w) = (grid.n_height, grid.n_theta);
    if range.len() != grid.len() {
        return Err(Error::invalid(
            "range",
            format!("has {} samples, the grid has {}", range.len(), grid.len()),
        ));
    }
    if disp.len() != support.len() * 3 {
        return Err(Error::invalid(
            "displacement",
            format!(
                "has {} values, the {} samples need {}",
                disp.len(),
                support.len(),
                support.len() * 3
            ),
        ));
    }
    if let Some(k) = disp.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid(
            "displacement",
            format!("sample {} is not finite", k / 3),
        ));
    }
    if let Some(&bad) = support.iter().find(|&&k| k < 0 || k as usize >= grid.len()) {
        return Err(Error::invalid(
            "support",
            format!("index {bad} is outside the grid of {} samples", grid.len()),
        ));
    }
    let moving: Vec<usize> = support
        .iter()
        .zip(disp.chunks_exact(3))
        .filter(|(_, d)| d.iter().any(|&v| v != 0.0))
        .map(|(&k, _)| k as usize)
        .collect();
    if moving.is_empty() {
        return Ok(None);
    }
    let step = grid.dy.min(median_radius(range, &moving).max(1.0) * grid.dtheta);
    // the samples that do not move are zero rows: the largest move over all rows is theirs
    let largest = disp.iter().fold(0.0f64, |m, &v| m.max(v.abs()));
    let margin = (largest / step).ceil() as usize + 2;
    let (r_lo, r_hi) = moving
        .iter()
        .fold((usize::MAX, 0), |(lo, hi), &k| (lo.min(k / w), hi.max(k / w)));
    let row0 = r_lo.saturating_sub(margin);
    let row1 = (r_hi + margin + 1).min(h);
    let mut occupied = vec![false; w];
    moving.iter().for_each(|&k| occupied[k % w] = true);
    let (col0, n_cols) = column_window(&occupied, margin, grid.is_periodic());
    Ok(Some(Window {
        col0,
        n_cols,
        row0,
        n_rows: row1 - row0,
    }))
}

/// The median of `|range|` over every 8th of the `moving` samples, the finite ones (1.0 when none
/// is): of an even count the mean of the two middle values, in f32 (as NumPy's median of the f32
/// values).
fn median_radius(range: &[f32], moving: &[usize]) -> f64 {
    let mut r: Vec<f32> = moving
        .iter()
        .step_by(8)
        .map(|&k| range[k].abs())
        .filter(|v| v.is_finite())
        .collect();
    if r.is_empty() {
        return 1.0;
    }
    r.sort_unstable_by(f32::total_cmp);
    let n = r.len();
    let med = if n % 2 == 1 {
        r[n / 2]
    } else {
        (r[n / 2 - 1] + r[n / 2]) / 2.0
    };
    med as f64
}

/// `(col0, n_cols)` of the smallest run of columns holding every `occupied` column (at least one)
/// plus `margin` either side, wrapping on a periodic grid (the run leaves out the largest gap
/// between occupied columns; the whole circle when the run and its margins would cover it).
fn column_window(occupied: &[bool], margin: usize, periodic: bool) -> (usize, usize) {
    let w = occupied.len();
    let cols: Vec<usize> = (0..w).filter(|&j| occupied[j]).collect();
    let (first, last) = (cols[0], cols[cols.len() - 1]);
    if !periodic {
        let c0 = first.saturating_sub(margin);
        return (c0, (last + margin + 1).min(w) - c0);
    }
    // the largest gap between occupied columns, cyclically (the first one on ties)
    let mut best = (0usize, 0usize); // (gap, index of the column before it)
    for (i, &c) in cols.iter().enumerate() {
        let next = if i + 1 < cols.len() { cols[i + 1] } else { first + w };
        if next - c > best.0 {
            best = (next - c, i);
        }
    }
    let start = cols[(best.1 + 1) % cols.len()];
    let width = w - best.0 + 1;
    if width + 2 * margin >= w {
        return (0, w);
    }
    ((start + w - margin) % w, width + 2 * margin)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compose_zeroes_short_moves_and_fades_both_terms() {
        let field = [1.0f32, 0.0, 0.0, 1e-4, 0.0, 0.0];
        let weight = [0.5, 1.0];
        let corr = [0.5, 2.0, 0.0, 0.0, 0.0, 0.0];
        let d = compose_displacement(&field, &weight, Some(&corr), 1e-3).unwrap();
        assert_eq!(&d[..3], &[0.75, 1.0, 0.0]);
        assert_eq!(&d[3..], &[0.0; 3]); // 1e-4 mm < 1e-3 mm: no move
        assert!(compose_displacement(&field, &weight[..1], None, 0.0).is_err());
        assert!(compose_displacement(&field, &weight, Some(&corr[..3]), 0.0).is_err());
        assert!(compose_displacement(&field, &weight, None, f64::NAN).is_err());
    }

    #[test]
    fn column_window_wraps_across_the_seam_and_leaves_out_the_largest_gap() {
        let mut occ = vec![false; 20];
        for j in [18, 19, 0, 1] {
            occ[j] = true;
        }
        assert_eq!(column_window(&occ, 2, true), (16, 8));
        assert_eq!(column_window(&occ, 2, false), (0, 20)); // open: no wrap, 0 .. 19 + 2
        occ.iter_mut().for_each(|v| *v = false);
        occ[5] = true;
        assert_eq!(column_window(&occ, 1, true), (4, 3));
        assert_eq!(column_window(&occ, 9, true), (16, 19));
        assert_eq!(column_window(&occ, 10, true), (0, 20));
    }

    #[test]
    fn support_window_none_when_nothing_moves_and_checks_indices() {
        let grid = CylGrid::new(8, 6, std::f64::consts::TAU / 8.0, 1.0, 0.0, 0.0).unwrap();
        let range = vec![50.0f32; 48];
        assert_eq!(support_window(&grid, &range, &[3, 4], &[0.0; 6]).unwrap(), None);
        assert!(support_window(&grid, &range, &[48], &[1.0, 0.0, 0.0]).is_err());
        assert!(support_window(&grid, &range, &[-1], &[1.0, 0.0, 0.0]).is_err());
        assert!(support_window(&grid, &range, &[3], &[f64::INFINITY, 0.0, 0.0]).is_err());
        let win = support_window(&grid, &range, &[2 * 8 + 3], &[0.5, 0.0, 0.0])
            .unwrap()
            .unwrap();
        // step = min(dy 1, 50 * 0.785) = 1 mm: margin ceil(0.5) + 2 = 3
        assert_eq!((win.row0, win.n_rows), (0, 6));
        assert_eq!((win.col0, win.n_cols), (0, 7));
    }

    #[test]
    fn the_fades_ends_are_the_cosines_own_bits() {
        // the shortcut of the clamped ends must give what the formula gives there
        assert_eq!(0.5 * (1.0 + 0.0f64.cos()), 1.0);
        assert_eq!(0.5 * (1.0 + std::f64::consts::PI.cos()), 0.0);
        let (inner, outer) = (60f64.to_radians(), 85f64.to_radians());
        for v in [-1.0, 0.0, inner, 1.2, 1.3, outer, 2.0, 4.0] {
            let t = ((v - inner) / (outer - inner)).clamp(0.0, 1.0);
            let formula = 0.5 * (1.0 + (std::f64::consts::PI * t).cos());
            assert_eq!(cosine_fade(v, inner, outer).to_bits(), formula.to_bits(), "{v}");
        }
    }

    #[test]
    fn cosine_fade_is_one_inside_zero_outside_and_half_in_the_middle() {
        let x = [-1.0, 0.0, 1.0, 2.0, 3.0, 9.0];
        let mut out = [0.0; 6];
        cosine_fade_into(&x, 1.0, 3.0, &mut out).unwrap();
        assert_eq!(&out[..3], &[1.0, 1.0, 1.0]);
        assert!((out[3] - 0.5).abs() < 1e-15);
        assert_eq!(&out[4..], &[0.0, 0.0]);
        cosine_fade_into(&x, 1.0, 1.0, &mut out).unwrap(); // a step
        assert_eq!(out, [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]);
        assert!(cosine_fade_into(&x, f64::NAN, 1.0, &mut out).is_err());
        assert!(cosine_fade_into(&x[..2], 0.0, 1.0, &mut out).is_err());
    }
}
