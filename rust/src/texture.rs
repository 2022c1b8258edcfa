//! The one bilinear sampler of an RGB `u8` texture at a uv coordinate, used by mesh -> scan
//! (`mesh_to_scan`, repeat wrap: a texture atlas that tiles) and mesh -> image (`render`, clamp
//! to the edge). One implementation, the edge rule a parameter.

/// What a tap outside the texture reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Edge {
    /// Wrap round (uv 1.1 reads uv 0.1).
    Repeat,
    /// Read the nearest edge pixel.
    Clamp,
}

/// Bilinear sample of an `height x width x 3` `u8` image (row 0 on top) at `(u, v)`, the origin
/// at the bottom-left, texel centres at `(i + 0.5) / width`. A non-finite coordinate reads
/// pixel 0 along that axis; a tap past the buffer reads 0.
pub(crate) fn sample_rgb(image: &[u8], width: usize, height: usize, u: f64, v: f64, edge: Edge) -> [f64; 3] {
    if width == 0 || height == 0 {
        return [0.0; 3];
    }
    let (xa, xb, fx) = taps(u * width as f64 - 0.5, width, edge);
    let (ya, yb, fy) = taps((1.0 - v) * height as f64 - 0.5, height, edge);
    let px = |xx: usize, yy: usize, ch: usize| image.get((yy * width + xx) * 3 + ch).copied().unwrap_or(0) as f64;
    [0, 1, 2].map(|ch| {
        (1.0 - fy) * ((1.0 - fx) * px(xa, ya, ch) + fx * px(xb, ya, ch))
            + fy * ((1.0 - fx) * px(xa, yb, ch) + fx * px(xb, yb, ch))
    })
}

/// The two texel indices along one axis of `n` texels and the fraction of the second.
fn taps(x: f64, n: usize, edge: Edge) -> (usize, usize, f64) {
    if !x.is_finite() {
        return (0, 0, 0.0);
    }
    match edge {
        Edge::Repeat => {
            let x0 = x.floor();
            let wrap = |a: f64| (a.rem_euclid(n as f64) as usize).min(n - 1);
            (wrap(x0), wrap(x0 + 1.0), x - x0)
        }
        Edge::Clamp => {
            let xc = x.clamp(0.0, (n - 1) as f64);
            let x0 = xc.floor() as usize;
            ((x0), (x0 + 1).min(n - 1), xc - x0 as f64)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 2 x 2 image, pixel (x, y) has red = 10 x + 100 y.
    fn img() -> Vec<u8> {
        let mut v = Vec::new();
        for y in 0..2u8 {
            for x in 0..2u8 {
                v.extend_from_slice(&[10 * x + 100 * y, 0, 0]);
            }
        }
        v
    }

    #[test]
    fn texel_centres_read_the_texel() {
        let im = img();
        for edge in [Edge::Repeat, Edge::Clamp] {
            // texel (1, 0) (top right): u = 0.75, v = 0.75
            assert_eq!(sample_rgb(&im, 2, 2, 0.75, 0.75, edge)[0], 10.0);
            assert_eq!(sample_rgb(&im, 2, 2, 0.25, 0.25, edge)[0], 100.0);
        }
    }

    #[test]
    fn edge_rule_decides_outside_taps() {
        let im = img();
        // u = 1.0 is half way between texel 1 and (repeat) texel 0 / (clamp) texel 1.
        assert_eq!(sample_rgb(&im, 2, 2, 1.0, 0.75, Edge::Repeat)[0], 5.0);
        assert_eq!(sample_rgb(&im, 2, 2, 1.0, 0.75, Edge::Clamp)[0], 10.0);
        assert_eq!(sample_rgb(&im, 2, 2, 0.5, 0.75, Edge::Clamp)[0], 5.0);
        assert_eq!(sample_rgb(&im, 2, 2, f64::NAN, 0.75, Edge::Clamp)[0], 0.0);
    }
}
