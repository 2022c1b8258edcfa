//! `den^(-b)` for a real `b` without a per-sample `powf` (the general-b weight path).
//!
//! Two evaluations, both fitted for this `b` at call time:
//!
//! * **Local polynomial** (most line / segment pairs). Over one 64-pixel segment, `a + dist`
//!   of a line that is not close to the segment varies by a small factor. The kernel bounds it
//!   per line and segment (`c <= den <= c T`, `c` rounded down to a grid of 16 steps per
//!   octave, so `c^(-b)` and `1 / c` come from two 16-entry tables) and evaluates
//!   `den^(-b) = c^(-b) (1 + y)^(-b)`, `y = den / c - 1` in `[0, T - 1]`, with one
//!   degree-[`DEG`] polynomial whose coefficients are scaled per line by `wc c^(-b) / c^j`:
//!   per pixel that is one add and [`DEG`] FMAs, no division, no bit manipulation (vector
//!   shifts and permutes are slow on the target Zen 1 cores). Relative error < 1.5e-6 (tested).
//! * **Exponent table + rational** (the rest: lines passing near the segment). `den = 2^e m`
//!   with `m` in `[1, 2)` (read from the float's bits). Then `den^(-b) = 2^(-b e) * m^(-b)`:
//!   the first factor comes from a 16-entry table indexed by `e` (two in-register permutes),
//!   the second from one [2/2] rational on `[1, 1.5]`; mantissas in `[1.5, 2)` are first
//!   divided by 1.5 and the factor `1.5^(-b)` applied (folded into the per-line constant,
//!   `Entry::wc15`). Relative error < 1e-6 (tested).
//!
//! Why these bounds suffice: the field is `X + sum w_i D_i / sum w_i`; relative weight errors
//! `eps_i` move it by at most `max |eps| * max |D_i - D_j|`, i.e. 2e-6 * 500 px = 1e-3 px for
//! displacements as large as the tests use, inside the 2e-3 px contract (the float32
//! rounding of the displacements themselves is ~3e-5 px).
//! The table covers 16 octaves of `a + dist`; wider ranges use the log2/exp2 path instead.

/// Degree of the local polynomial.
pub(crate) const DEG: usize = 5;
/// Ratio `T` covered by the local polynomial: `c <= den <= c T`.
pub(crate) const SPAN: f64 = 1.3;
/// Grid of `c`: `1 + j / 16` times a power of two (the low 19 mantissa bits cleared).
pub(crate) const GRID_BITS: i32 = 19;

/// Constants of the table path, all f32 as the kernel uses them.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PowTable {
    /// Entry `E mod 16` is `2^(-b (E - 127))` for the biased exponents `E` of `[a, den_max]`
    /// (at most 16 consecutive values), so the kernel indexes with `E` itself.
    pub table: [f32; 16],
    /// `m^(-b) ~ (p0 + p1 s + p2 s^2) / (1 + q1 s + q2 s^2)` with `s = 4 m - 5` (`m` in
    /// [1, 1.5] -> `s` in [-1, 1]): `[p0, p1, p2, q1, q2]`. A [2/2] rational is as accurate as a
    /// degree-9 polynomial here, and its one division runs on the otherwise idle divider.
    pub rat: [f32; 5],
    /// `(1 + j / 16)^(-b)`, j = 0..16 (the grid of `c`).
    pub mant: [f32; 16],
    /// `pj[i][j] = poly_i / (1 + j / 16)^i` where `(1 + y)^(-b) ~ sum_i poly_i y^i` on
    /// `[0, SPAN - 1]`: with `c = 2^E (1 + j / 16)`, `q_i = wc c^(-b) 2^(-i E) pj[i][j]`.
    pub pj: [[f32; 16]; DEG + 1],
}

fn biased_exponent(x: f32) -> i32 {
    ((x.to_bits() >> 23) & 0xff) as i32
}

/// The table for `den` in `[a, den_max]`, or None when that is more than 16 octaves (or `a`
/// is not a normal f32).
pub(crate) fn pow_table(b: f64, a: f64, den_max: f64) -> Option<PowTable> {
    let (lo, hi) = (a as f32, den_max as f32);
    if !(lo.is_normal() && hi.is_normal()) {
        return None;
    }
    let (e0, e1) = (biased_exponent(lo), biased_exponent(hi));
    if e1 - e0 >= 16 {
        return None;
    }
    let mut table = [0f32; 16];
    for e in e0..e0 + 16 {
        table[(e % 16) as usize] = (-b * (e - 127) as f64).exp2() as f32;
    }
    let rat = fit(b);
    // The fit is checked, not trusted (near b = 1 the [2/2] problem is degenerate): a worse
    // fit falls back to the log2 / exp2 path.
    // Evaluated in f32 as the kernel does (cancellation in a near-degenerate fit shows there).
    let [p0, p1, p2, q1, q2] = rat;
    let worst = (0..=1024)
        .map(|j| {
            let m = 1.0f32 + j as f32 / 2048.0;
            let s = m.mul_add(4.0, -5.0);
            let approx = p2.mul_add(s, p1).mul_add(s, p0) / q2.mul_add(s, q1).mul_add(s, 1.0);
            (approx as f64 / (m as f64).powf(-b) - 1.0).abs()
        })
        .fold(0.0f64, f64::max);
    if worst >= 6e-7 {
        return None;
    }
    let mant = std::array::from_fn(|j| (1.0 + j as f64 / 16.0).powf(-b) as f32);
    let poly = fit_poly(b);
    let pj =
        std::array::from_fn(|i| std::array::from_fn(|j| (poly[i] * (1.0 + j as f64 / 16.0).powi(-(i as i32))) as f32));
    Some(PowTable { table, rat, mant, pj })
}

/// The kernel's local-polynomial weight in scalar f32, same operations and order
/// (`kernel.rs`, `localise8` + `run_local`): `wc den^(-b)` for `den` in `[c, c SPAN]`, where
/// `c` is `den_lo` rounded down to the grid. Tests only.
#[cfg(test)]
pub(crate) fn local_weight(t: &PowTable, a: f32, wc: f32, den_lo: f32, dist: f32) -> f32 {
    let bits = den_lo.to_bits() & !((1u32 << GRID_BITS) - 1);
    let c = f32::from_bits(bits);
    let e = (bits >> 23) as usize;
    let j = ((bits >> GRID_BITS) & 15) as usize;
    let k = wc * (t.table[e % 16] * t.mant[j]);
    let ic = f32::from_bits((254 - e as u32) << 23);
    let x = dist + (a - c);
    let mut s = k;
    let mut q = [0f32; DEG + 1];
    for (qi, pt) in q.iter_mut().zip(t.pj.iter()) {
        *qi = s * pt[j];
        s *= ic;
    }
    q[..DEG].iter().rev().fold(q[DEG], |w, qi| w.mul_add(x, *qi))
}

/// `(1 + y)^(-b)` on `[0, SPAN - 1]`: least squares of the relative error at Chebyshev nodes,
/// reweighted towards minimax (Lawson), solved in the centred variable `z` in `[-1, 1]` (well
/// conditioned) and expanded to powers of `y` at the end (f64 throughout).
fn fit_poly(b: f64) -> [f64; DEG + 1] {
    const N: usize = 96;
    const M: usize = DEG + 1;
    let h = 0.5 * (SPAN - 1.0);
    let zs: Vec<f64> = (0..N)
        .map(|j| (std::f64::consts::PI * (j as f64 + 0.5) / N as f64).cos())
        .collect();
    let f = |z: f64| (1.0 + h * (z + 1.0)).powf(-b);
    let mut wt = vec![1.0f64; N];
    let mut c = [0f64; M];
    for _ in 0..30 {
        let mut m = [[0f64; M]; M];
        let mut r = [0f64; M];
        for (z, w) in zs.iter().zip(&wt) {
            let fz = f(*z);
            let mut row = [0f64; M];
            let mut zp = 1.0;
            for v in row.iter_mut() {
                *v = zp / fz;
                zp *= z;
            }
            for i in 0..M {
                for j in 0..M {
                    m[i][j] += w * row[i] * row[j];
                }
                r[i] += w * row[i];
            }
        }
        c = solve(m, r);
        let errs: Vec<f64> = zs
            .iter()
            .map(|z| {
                let p = c.iter().rev().fold(0.0, |acc, ck| acc * z + ck);
                (p / f(*z) - 1.0).abs()
            })
            .collect();
        let emax = errs.iter().cloned().fold(1e-300, f64::max);
        for (w, e) in wt.iter_mut().zip(&errs) {
            *w *= 1.0 + e / emax;
        }
        let s: f64 = wt.iter().sum();
        wt.iter_mut().for_each(|w| *w *= N as f64 / s);
    }
    // z = y / h - 1: expand sum c_k (y / h - 1)^k into powers of y.
    let mut out = [0f64; M];
    for (k, ck) in c.iter().enumerate() {
        // (y / h - 1)^k = sum_j C(k, j) (y / h)^j (-1)^(k - j)
        let mut binom = 1.0f64;
        for (j, o) in out.iter_mut().enumerate().take(k + 1) {
            let sign = if (k - j) % 2 == 0 { 1.0 } else { -1.0 };
            *o += ck * binom * sign * h.powi(-(j as i32));
            binom = binom * (k - j) as f64 / (j + 1) as f64;
        }
    }
    out
}

/// Weighted linearised least squares (Loeb's iteration) for the [2/2] rational of `m^(-b)`
/// on [1, 1.5], minimising the relative error at 64 Chebyshev nodes.
fn fit(b: f64) -> [f32; 5] {
    const N: usize = 64;
    let xs: Vec<f64> = (0..N)
        .map(|j| (std::f64::consts::PI * (j as f64 + 0.5) / N as f64).cos())
        .collect();
    let mut wt = vec![1.0f64; N];
    let mut sol = [1.0, 0.0, 0.0, 0.0, 0.0];
    for _ in 0..8 {
        // Rows (P(x) - f Q~(x)) / f = 1 with Q~ = q1 x + q2 x^2, scaled by 1 / |Q|.
        let mut m = [[0f64; 5]; 5];
        let mut r = [0f64; 5];
        for (x, w) in xs.iter().zip(&wt) {
            let f = ((x + 5.0) / 4.0).powf(-b);
            let row = [1.0 / f, x / f, x * x / f, -x, -x * x].map(|v| v * w);
            for i in 0..5 {
                for j in 0..5 {
                    m[i][j] += row[i] * row[j];
                }
                r[i] += row[i] * w;
            }
        }
        sol = solve(m, r);
        for (x, w) in xs.iter().zip(wt.iter_mut()) {
            *w = 1.0 / (1.0 + sol[3] * x + sol[4] * x * x).abs();
        }
    }
    sol.map(|c| c as f32)
}

/// Gaussian elimination with partial pivoting (a small well-conditioned system).
fn solve<const M: usize>(mut m: [[f64; M]; M], mut r: [f64; M]) -> [f64; M] {
    for c in 0..M {
        let p = (c..M)
            .max_by(|&i, &j| m[i][c].abs().total_cmp(&m[j][c].abs()))
            .unwrap_or(c);
        m.swap(c, p);
        r.swap(c, p);
        let (pivot_row, pivot_r) = (m[c], r[c]);
        for (row, ri) in m.iter_mut().zip(r.iter_mut()).skip(c + 1) {
            let f = row[c] / pivot_row[c];
            for (a, pv) in row.iter_mut().zip(pivot_row.iter()).skip(c) {
                *a -= f * pv;
            }
            *ri -= f * pivot_r;
        }
    }
    let mut x = [0f64; M];
    for c in (0..M).rev() {
        let s: f64 = (c + 1..M).map(|j| m[c][j] * x[j]).sum();
        x[c] = (r[c] - s) / m[c][c];
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The kernel's evaluation order, in scalar f32 (FMA where the kernel uses one).
    fn eval(t: &PowTable, b: f64, den: f32) -> f32 {
        let i = den.to_bits();
        let k = ((i >> 23) % 16) as usize;
        let m = f32::from_bits((i & 0x7f_ffff) | 0x3f80_0000);
        let hiq = i & (1 << 22) != 0;
        let s = m.mul_add(if hiq { 8.0 / 3.0 } else { 4.0 }, -5.0);
        let [p0, p1, p2, q1, q2] = t.rat;
        let p = p2.mul_add(s, p1).mul_add(s, p0);
        let q = q2.mul_add(s, q1).mul_add(s, 1.0);
        let fj = if hiq { 1.5f64.powf(-b) as f32 } else { 1.0 };
        (fj * t.table[k]) * p / q
    }

    #[test]
    fn relative_error_below_1e6() {
        // b in {0.5, 1, 1.5, 2} never take this path; everything in between does.
        for b in (0..=150)
            .map(|k| 0.5 + k as f64 * 0.01)
            .filter(|b| ![0.5, 1.0, 1.5, 2.0].contains(b))
        {
            let Some(t) = pow_table(b, 1.0, 3000.0) else {
                assert!((b - 1.0).abs() < 0.02, "b = {b}: no table");
                continue;
            };
            let mut worst = 0f64;
            let mut d = 1.0f32;
            while d < 3000.0 {
                let got = eval(&t, b, d) as f64;
                let want = (d as f64).powf(-b);
                worst = worst.max((got / want - 1.0).abs());
                d *= 1.003_7;
            }
            assert!(worst < 1e-6, "b = {b}: {worst}");
        }
    }

    /// The local polynomial as the kernel evaluates it (f32, same order), over its whole span
    /// and every grid position of `c` within a few octaves, against f64 `powf`.
    #[test]
    fn local_polynomial_relative_error_below_1_5e6() {
        let a = 1.0f32;
        for b in (0..=150)
            .map(|k| 0.5 + k as f64 * 0.01)
            .filter(|b| ![0.5, 1.0, 1.5, 2.0].contains(b))
        {
            let Some(t) = pow_table(b, a as f64, 3000.0) else {
                continue;
            };
            let wc = 3.7f32;
            let mut worst = 0f64;
            // den_lo on the grid and between grid points; den over [c, c SPAN].
            let mut den_lo = 1.0f32;
            while den_lo < 1500.0 {
                let c = f32::from_bits(den_lo.to_bits() & !((1u32 << GRID_BITS) - 1)) as f64;
                for s in 0..=64 {
                    let den = c * (1.0 + (SPAN - 1.0) * s as f64 / 64.0);
                    let dist = (den - a as f64) as f32;
                    let den = a as f64 + dist as f64;
                    let got = local_weight(&t, a, wc, den_lo, dist) as f64;
                    let want = wc as f64 * den.powf(-b);
                    worst = worst.max((got / want - 1.0).abs());
                }
                den_lo *= 1.029;
            }
            assert!(worst < 1.5e-6, "b = {b}: {worst}");
        }
    }

    #[test]
    fn too_wide_ranges_fall_back() {
        assert!(pow_table(1.3, 1e-3, 1e4).is_none());
        assert!(pow_table(1.3, 0.0, 1e4).is_none());
        assert!(pow_table(1.3, 0.5, 1e4).is_some());
    }
}
