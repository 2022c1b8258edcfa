//! `den^(-b)` for a real `b` without a per-sample `powf` (the general-b weight path).
//!
//! `den = 2^e * m` with `m` in `[1, 2)` (read from the float's bits). Then
//! `den^(-b) = 2^(-b e) * m^(-b)`: the first factor comes from a 16-entry table indexed by `e`
//! (two in-register permutes), the second from one degree-6 polynomial fitted for this `b` at
//! call time on `[1, 1.5]`; mantissas in `[1.5, 2)` are first divided by 1.5 and the factor
//! `1.5^(-b)` applied (folded into the per-line constant, `Entry::wc15`). Relative error < 2.5e-6 (tested), so the field keeps its 2e-3 px contract.
//! The table covers 16 octaves of `a + dist`; wider ranges use the log2/exp2 path instead.

/// Constants of the table path, all f32 as the kernel uses them.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PowTable {
    /// Entry `E mod 16` is `2^(-b (E - 127))` for the biased exponents `E` of `[a, den_max]`
    /// (at most 16 consecutive values), so the kernel indexes with `E` itself.
    pub table: [f32; 16],
    /// Monomial coefficients of `m^(-b)` in `s = 4 m - 5` (`m` in [1, 1.5] -> `s` in [-1, 1]).
    pub poly: [f32; DEG + 1],
}

/// Degree of the mantissa polynomial: 6 keeps the relative error < 2.5e-6, i.e. a field error
/// below 2.5e-6 times the spread of the displacements (< 1e-3 px even for 400 px spreads).
pub(crate) const DEG: usize = 6;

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
    Some(PowTable { table, poly: fit(b) })
}

/// Chebyshev interpolation of `m^(-b)` on [1, 1.5] at 32 nodes, degree 7, as monomials in s.
fn fit(b: f64) -> [f32; DEG + 1] {
    const N: usize = 32;
    let mut cheb = [0f64; DEG + 1];
    for j in 0..N {
        let x = (std::f64::consts::PI * (j as f64 + 0.5) / N as f64).cos();
        let fx = ((x + 5.0) / 4.0).powf(-b);
        let (mut t0, mut t1) = (1.0, x);
        for (k, c) in cheb.iter_mut().enumerate() {
            let tk = if k == 0 { t0 } else { t1 };
            *c += 2.0 / N as f64 * fx * tk;
            if k >= 1 {
                let t2 = 2.0 * x * t1 - t0;
                t0 = t1;
                t1 = t2;
            }
        }
    }
    cheb[0] *= 0.5;
    // T_k as monomial coefficient vectors: T_{k+1} = 2 s T_k - T_{k-1}.
    let mut mono = [0f64; DEG + 1];
    let (mut tm1, mut t) = ([0f64; DEG + 1], [0f64; DEG + 1]);
    t[0] = 1.0;
    for (k, ck) in cheb.iter().enumerate() {
        if k == 1 {
            tm1 = t;
            t = [0.0; DEG + 1];
            t[1] = 1.0;
        } else if k > 1 {
            let mut nx = [0f64; DEG + 1];
            for i in 0..DEG {
                nx[i + 1] += 2.0 * t[i];
            }
            for i in 0..=DEG {
                nx[i] -= tm1[i];
            }
            tm1 = t;
            t = nx;
        }
        for i in 0..=DEG {
            mono[i] += ck * t[i];
        }
    }
    mono.map(|c| c as f32)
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
        let mut p = t.poly[DEG];
        for c in t.poly[..DEG].iter().rev() {
            p = p.mul_add(s, *c);
        }
        let fj = if hiq { 1.5f64.powf(-b) as f32 } else { 1.0 };
        t.table[k] * (fj * p)
    }

    #[test]
    fn relative_error_below_2_5e6() {
        for b in [0.5, 0.77, 1.0, 1.25, 1.6, 1.93, 2.0] {
            let t = pow_table(b, 1.0, 3000.0).unwrap();
            let mut worst = 0f64;
            let mut d = 1.0f32;
            while d < 3000.0 {
                let got = eval(&t, b, d) as f64;
                let want = (d as f64).powf(-b);
                worst = worst.max((got / want - 1.0).abs());
                d *= 1.000_37;
            }
            assert!(worst < 2.5e-6, "b = {b}: {worst}");
        }
    }

    #[test]
    fn too_wide_ranges_fall_back() {
        assert!(pow_table(1.3, 1e-3, 1e4).is_none());
        assert!(pow_table(1.3, 0.0, 1e4).is_none());
        assert!(pow_table(1.3, 0.5, 1e4).is_some());
    }
}
