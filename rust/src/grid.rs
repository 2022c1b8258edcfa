//! The cylindrical sampling grid shared by range images and textures.

use crate::error::{Error, Result};
use std::f64::consts::TAU;

/// Sampling grid of a cylindrical scan: `n_theta` columns around the axis, `n_height` rows along
/// it. Column `j` is at `theta0 + j * dtheta` (rad); row `i` at `y0 + (n_height - 1 - i) * dy`
/// (mm), so row 0 is the top of the head.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CylGrid {
    /// Number of columns (longitudes).
    pub n_theta: usize,
    /// Number of rows (latitudes).
    pub n_height: usize,
    /// Angular step between columns, radians (> 0).
    pub dtheta: f64,
    /// Height step between rows, millimetres (> 0).
    pub dy: f64,
    /// Angle of column 0, radians.
    pub theta0: f64,
    /// Height of the **bottom** row (row `n_height - 1`), millimetres.
    pub y0: f64,
}

/// Largest number of samples a grid may hold (2^28, i.e. 16384 x 16384): a hostile header
/// must not make us allocate gigabytes.
pub const MAX_SAMPLES: usize = 1 << 28;

impl CylGrid {
    /// A validated grid. Errors name the offending field.
    pub fn new(n_theta: usize, n_height: usize, dtheta: f64, dy: f64, theta0: f64, y0: f64) -> Result<Self> {
        let g = CylGrid {
            n_theta,
            n_height,
            dtheta,
            dy,
            theta0,
            y0,
        };
        g.validate()?;
        Ok(g)
    }

    /// Check sizes and finiteness.
    pub fn validate(&self) -> Result<()> {
        if self.n_theta == 0 || self.n_height == 0 {
            return Err(Error::invalid(
                "grid",
                format!("empty grid ({} x {})", self.n_height, self.n_theta),
            ));
        }
        match self.n_theta.checked_mul(self.n_height) {
            Some(n) if n <= MAX_SAMPLES => {}
            _ => {
                return Err(Error::invalid(
                    "grid",
                    format!(
                        "{} x {} samples exceed the limit of {MAX_SAMPLES}",
                        self.n_height, self.n_theta
                    ),
                ))
            }
        }
        for (name, v, positive) in [
            ("dtheta", self.dtheta, true),
            ("dy", self.dy, true),
            ("theta0", self.theta0, false),
            ("y0", self.y0, false),
        ] {
            if !v.is_finite() || (positive && v <= 0.0) {
                let want = if positive { "finite and > 0" } else { "finite" };
                return Err(Error::invalid(name, format!("must be {want}, got {v}")));
            }
        }
        Ok(())
    }

    /// Number of samples, `n_theta * n_height`.
    pub fn len(&self) -> usize {
        self.n_theta * self.n_height
    }

    /// True when the grid has no samples (never for a validated grid).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Angle of a (fractional) column, radians.
    #[inline]
    pub fn theta(&self, col: f64) -> f64 {
        self.theta0 + col * self.dtheta
    }

    /// Height of a (fractional) row, millimetres.
    #[inline]
    pub fn height(&self, row: f64) -> f64 {
        self.y0 + (self.n_height as f64 - 1.0 - row) * self.dy
    }

    /// Fractional column of an angle (not wrapped).
    #[inline]
    pub fn col_of(&self, theta: f64) -> f64 {
        (theta - self.theta0) / self.dtheta
    }

    /// Fractional row of a height.
    #[inline]
    pub fn row_of(&self, height: f64) -> f64 {
        self.n_height as f64 - 1.0 - (height - self.y0) / self.dy
    }

    /// True when the columns cover the whole circle, so that the last column neighbours the
    /// first (within half a column: Echo's rounded LGINCR gives 512 * 12272 urad = 2pi + 79 urad).
    pub fn is_periodic(&self) -> bool {
        ((self.n_theta as f64) * self.dtheta - TAU).abs() <= 0.5 * self.dtheta
    }

    /// The point of radius `r` (mm) at fractional (col, row), in the Cyberware/VTK axes.
    #[inline]
    pub fn point(&self, col: f64, row: f64, r: f64) -> [f64; 3] {
        let (s, c) = self.theta(col).sin_cos();
        [r * s, self.height(row), -r * c]
    }

    /// Inverse of [`CylGrid::point`]: fractional (col, row) and radius of a point. The column is
    /// wrapped into `[0, n_theta)` when the grid is periodic.
    #[inline]
    pub fn locate(&self, p: [f64; 3]) -> (f64, f64, f64) {
        let r = (p[0] * p[0] + p[2] * p[2]).sqrt();
        let theta = p[0].atan2(-p[2]);
        let mut col = self.col_of(theta);
        if self.is_periodic() {
            col = col.rem_euclid(self.n_theta as f64);
        } else {
            // bring the angle into the branch closest to the grid's range
            let turn = TAU / self.dtheta;
            let mid = 0.5 * (self.n_theta as f64 - 1.0);
            col -= ((col - mid) / turn).round() * turn;
        }
        (col, self.row_of(p[1]), r)
    }

    /// Metric size of one pixel at radius `r` (mm): `(r * dtheta, dy)`.
    #[inline]
    pub fn pixel_scale(&self, r: f64) -> (f64, f64) {
        (r * self.dtheta, self.dy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> CylGrid {
        CylGrid::new(512, 400, TAU / 512.0, 0.8, 0.0, 10.0).unwrap()
    }

    #[test]
    fn row_zero_is_top() {
        let g = grid();
        assert_eq!(g.height(399.0), 10.0);
        assert!((g.height(0.0) - (10.0 + 399.0 * 0.8)).abs() < 1e-12);
    }

    #[test]
    fn point_and_locate_are_inverse() {
        let g = grid();
        for &(c, r, rad) in &[(0.0, 0.0, 100.0), (255.5, 17.25, 80.0), (511.9, 399.0, 120.0)] {
            let p = g.point(c, r, rad);
            let (c2, r2, rad2) = g.locate(p);
            assert!((c2 - c).abs() < 1e-9, "{c} {c2}");
            assert!((r2 - r).abs() < 1e-9);
            assert!((rad2 - rad).abs() < 1e-9);
        }
    }

    #[test]
    fn theta_zero_faces_minus_z() {
        let p = grid().point(0.0, 0.0, 1.0);
        assert!(p[0].abs() < 1e-12 && (p[2] + 1.0).abs() < 1e-12);
    }

    #[test]
    fn rejects_bad_grids() {
        assert!(CylGrid::new(0, 4, 1.0, 1.0, 0.0, 0.0).is_err());
        assert!(CylGrid::new(4, 4, f64::NAN, 1.0, 0.0, 0.0).is_err());
        assert!(CylGrid::new(4, 4, 1.0, -1.0, 0.0, 0.0).is_err());
        assert!(CylGrid::new(1 << 20, 1 << 20, 1.0, 1.0, 0.0, 0.0).is_err());
    }

    #[test]
    fn echo_grid_is_periodic() {
        let g = CylGrid::new(512, 512, 12272e-6, 0.8, 0.0, 0.0).unwrap();
        assert!(g.is_periodic());
        let g = CylGrid::new(135, 512, 12272e-6, 0.8, 0.0, 0.0).unwrap();
        assert!(!g.is_periodic());
    }
}
